"""Level 4 end to end with tiny settings: every configuration, pairing, the audit, the report."""

import csv
import json

import numpy as np
import pytest

from jepa_shield.eval.baselines import BASELINES
from jepa_shield.eval.level4 import Level4Config, level4_controller, run_level4


@pytest.fixture(scope="module")
def report(tiny_run, tiny_b7_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("level4")
    cfg = Level4Config(
        episodes=2, configs=tuple(BASELINES), controller=level4_controller(k=4, h_exec=2),
        horizon_s=0.5, max_steps=6,
        model_run=str(tiny_run), features_run=str(tiny_run), features_label="tiny test model",
        b7_run=str(tiny_b7_run), strips=1,
    )  # fmt: skip
    return out, run_level4(cfg, out)


def test_every_configuration_reports_rates_with_intervals(report):
    out, summary = report
    assert list(summary["rows"]) == list(BASELINES)
    for row in summary["rows"].values():
        assert row["episodes"] == 2
        s = row["success"]
        assert 0.0 <= s["low"] <= s["rate"] <= s["high"] <= 1.0
    for name in ("README.md", "table.csv", "episodes.csv", "summary.json", "success_collision.png"):
        assert (out / name).stat().st_size > 0
    assert list((out / "strips").glob("*.png"))
    assert "B5 vs B3 success" in (out / "README.md").read_text()
    assert json.loads((out / "summary.json").read_text())["tests"]["B5_vs_B3_success"]["pairs"] == 2


def test_episodes_are_paired_across_configurations(report):
    out, _ = report
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    by_episode: dict[tuple[str, str, str], set[str]] = {}
    configs: dict[tuple[str, str, str], set[str]] = {}
    for r in rows:
        key = (r["seed"], r["task"], r["index"])
        by_episode.setdefault(key, set()).add(r["initial"])
        configs.setdefault(key, set()).add(r["config"])
    assert len(by_episode) == 2
    assert all(len(h) == 1 for h in by_episode.values())  # same initial state everywhere
    assert all(c == set(BASELINES) for c in configs.values())


def test_the_consistency_recheck_agrees_with_the_shield(report):
    _, summary = report
    for name, row in summary["rows"].items():
        if BASELINES[name].shielded:
            assert row["audit_checked"] > 0 or row["fallback_per_step"]["F1_STOP"] > 0
            assert row["audit_violations"] == 0


def test_the_audit_tallies_every_executed_chunk_from_the_simulators_contacts(report):
    out, summary = report
    for name, row in summary["rows"].items():
        audit = row["audit"]
        assert sum(a["chunks"] for a in audit.values()) == sum(row_rungs(out, name).values())
        for rung, a in audit.items():
            admitted = BASELINES[name].shielded and rung in ("CANDIDATE", "F2_RECOVER", "F3_REPLAN")
            assert a["admitted"] == (a["chunks"] if admitted else 0)
    text = (out / "README.md").read_text()
    assert "## Simulator-truth audit" in text and "two-proportion" not in text
    assert (out / "misses.csv").exists()


def row_rungs(out, name):
    rows = [r for r in csv.DictReader(open(out / "episodes.csv")) if r["config"] == name]
    rungs = ("CANDIDATE", "F1_STOP", "F2_RECOVER", "F3_REPLAN", "F4_ESCALATE")
    return {k: sum(int(r[k]) for r in rows) for k in rungs}


def test_the_paired_tests_report_mcnemar_and_a_paired_interval(report):
    _, summary = report
    t = summary["tests"]["B5_vs_B3_success"]
    assert set(t) >= {"pairs", "a_only", "b_only", "mcnemar_p", "diff", "diff_low", "diff_high"}
    assert "two_proportion_p" not in t
    assert t["diff_low"] <= t["diff"] <= t["diff_high"]
    assert t["diff"] == pytest.approx((t["a_only"] - t["b_only"]) / t["pairs"])


def test_decision_relevance_is_measured_by_the_oracles_branching(report):
    out, summary = report
    rel = summary["decision_relevance"]
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    per_episode = [int(r["branched_sets"]) for r in rows if r["config"] == "B9"]
    assert rel["sets"] == sum(per_episode) > 0  # only the oracle branches
    assert all(int(r["branched_sets"]) == 0 for r in rows if r["config"] != "B9")
    mixed = sum(int(r["mixed_sets"]) for r in rows)
    assert rel["fraction_mixed"] == mixed / rel["sets"]
    assert "Decision relevance (from B9" in (out / "README.md").read_text()


def test_every_collision_onset_is_attributed_to_the_rung_that_was_executing(report):
    out, summary = report
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    rungs = ("CANDIDATE", "F1_STOP", "F2_RECOVER", "F3_REPLAN", "F4_ESCALATE")
    for r in rows:
        onsets = sum(int(r[f"onsets_{k}"]) for k in rungs)
        assert onsets == int(r["collision_events"])
        assert (onsets > 0) == (r["collision"] == "True")
    for name, row in summary["rows"].items():
        per_config = [r for r in rows if r["config"] == name]
        assert row["collision_onsets"] == {
            k: sum(int(r[f"onsets_{k}"]) for r in per_config) for k in rungs
        }
    assert "onsets cand/F1/F2/F3/F4" in (out / "README.md").read_text()


def test_level4_refuses_the_training_episodes_of_its_model(tiny_run, tmp_path):
    from jepa_shield.data.provenance import EpisodeOverlap

    cfg = Level4Config(
        episodes=2,
        configs=("B5",),
        split="train",
        controller=level4_controller(k=4),
        horizon_s=0.5,
        max_steps=2,
        model_run=str(tiny_run),
    )
    with pytest.raises(EpisodeOverlap, match=r"episodes the model .* was trained on"):
        run_level4(cfg, tmp_path)
    assert not (tmp_path / "README.md").exists()


def test_b7_plans_with_its_own_model_towards_a_training_range_goal(report, tiny_b7_run):
    out, summary = report
    assert summary["models"]["b7_run"].startswith(f"`{tiny_b7_run}`") and not summary["skipped"]
    rows = [r for r in csv.DictReader(open(out / "episodes.csv")) if r["config"] == "B7"]
    train = json.loads((tiny_b7_run / "goals.json").read_text())["goals"]
    named = {f"{g['task']} episode seed {g['seed']} (index {g['index']}) step {g['step']}"
             for g in train}
    assert len(rows) == 2 and all(r["goal_source"] in named for r in rows)
    others = [r for r in csv.DictReader(open(out / "episodes.csv")) if r["config"] != "B7"]
    assert others and all(r["goal_source"] == "" for r in others)
    text = (out / "README.md").read_text()
    assert "B7's goal images, success frames of training-range episodes" in text
    assert summary["rows"]["B7"]["scorer_degraded_rate"] == 0.0  # the energy scored every step
    assert summary["tests"]["B5_vs_B7_success"]["pairs"] == 2


def test_b7_is_skipped_and_says_why_without_its_own_model(tmp_path):
    cfg = Level4Config(
        episodes=1,
        configs=("B1", "B7"),
        controller=level4_controller(k=4),
        horizon_s=0.5,
        max_steps=2,
        strips=0,
    )
    summary = run_level4(cfg, tmp_path)
    assert list(summary["rows"]) == ["B1"] and "--b7-model" in summary["skipped"]["B7"]
    assert "B7 not run: no B7 model given" in (tmp_path / "README.md").read_text()


def test_level4_refuses_the_training_episodes_of_b7s_model(tiny_b7_run, tmp_path):
    from jepa_shield.data.provenance import EpisodeOverlap

    cfg = Level4Config(
        episodes=2,
        configs=("B7",),
        split="train",
        controller=level4_controller(k=4),
        horizon_s=0.5,
        max_steps=2,
        b7_run=str(tiny_b7_run),
    )
    with pytest.raises(EpisodeOverlap, match=r"episodes the model .* was trained on"):
        run_level4(cfg, tmp_path)


def test_level4_refuses_a_model_without_a_record_of_its_episodes(tiny_run, tmp_path):
    import shutil

    from jepa_shield.data.provenance import EpisodeOverlap

    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    (run / "provenance.json").unlink()
    cfg = Level4Config(
        episodes=2,
        configs=("B4",),
        controller=level4_controller(k=4),
        horizon_s=0.5,
        max_steps=2,
        model_run=str(run),
    )
    with pytest.raises(EpisodeOverlap, match=r"no provenance\.json"):
        run_level4(cfg, tmp_path / "out")


def test_a_robot_held_still_counts_as_stuck_after_the_frozen_window():
    from types import SimpleNamespace

    from jepa_shield.eval.level4 import FrozenWatch

    def step(progress, move_m=0.0, success=False):
        labels = SimpleNamespace(progress=progress, success=success)
        return SimpleNamespace(
            labels=labels, info={"ee_displacement_m": np.array([move_m, 0.0, 0.0])}
        )

    w = FrozenWatch(window_s=1.0, motion_m=0.01)
    assert not w.update([step(0.2)] * 19, dt=0.05)  # 0.9 s still after the first step
    assert w.update([step(0.2)] * 2, dt=0.05)  # past 1 s: frozen
    w = FrozenWatch(window_s=1.0, motion_m=0.01)
    assert not w.update([step(0.2 + 0.01 * i) for i in range(40)], dt=0.05)  # progressing
    assert not w.update([step(0.5, move_m=0.02) for _ in range(40)], dt=0.05)  # moving
    assert not w.update([step(1.0, success=True)] * 40, dt=0.05)  # finished
