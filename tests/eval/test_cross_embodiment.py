"""The cross-embodiment experiment end to end on tiny data: every model is trained, every
(embodiment, model) row of level 2 is measured on that embodiment's test split, the onboarding
rows score the held-out robot without retraining, and the report holds the tables."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from _xemb_data import TINY_CONFIG, write_dataset

from jepa_shield.eval.cross_embodiment import (
    CrossEmbodimentConfig,
    level4_jobs,
    pairs,
    run_cross_embodiment,
)

ROBOTS = ("sawyer", "panda", "mobile_manipulator")


@pytest.fixture(scope="module")
def experiment(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    base = tmp_path_factory.mktemp("xemb")
    (base / "tiny.yaml").write_text(TINY_CONFIG)
    data = tuple((r, str(write_dataset(base / r, r))) for r in ROBOTS)
    cfg = CrossEmbodimentConfig(
        data=data, config=str(base / "tiny.yaml"), command="jepa-shield eval cross-embodiment ..."
    )
    out = base / "report"
    return out, run_cross_embodiment(cfg, out)


def test_every_model_is_evaluated_on_every_embodiment(experiment: tuple[Path, dict]) -> None:
    _, summary = experiment
    assert summary["held_out"] == "mobile_manipulator"
    assert summary["pooled"] == ["sawyer", "panda"]
    keys = {(r["embodiment"], r["model"]) for r in summary["level2"]}
    for robot in ("sawyer", "panda"):
        assert {(robot, m) for m in ("own", "pooled", "pooled-no-erob")} <= keys
    onboarding = {m for e, m in keys if e == "mobile_manipulator"}
    assert onboarding == {"own", "pooled zero-shot", "pooled zero-shot + its calibration",
                          "pooled-no-erob zero-shot", "pooled-no-erob zero-shot + its calibration"}
    for r in summary["level2"]:
        assert r["n_test"] > 0 and 0 < r["pos_rate_coll"] < 1, r  # the tiny data has both classes
        assert 0.0 <= r["auroc"] <= 1.0 and 0.0 <= r["brier"] <= 1.0
    # The two zero-shot rows share the weights (only temperature and threshold differ), so their
    # latent predictions are the same; the pooled model's differ from the robot's own model's.
    rows = {(r["embodiment"], r["model"]): r for r in summary["level2"]}
    a = rows[("mobile_manipulator", "pooled zero-shot")]
    b = rows[("mobile_manipulator", "pooled zero-shot + its calibration")]
    assert a["latent_err"] == b["latent_err"] and a["n_test"] == b["n_test"]
    assert a["latent_err"] != rows[("mobile_manipulator", "own")]["latent_err"]
    assert a["temperature"] != b["temperature"]  # fitted on different calibration splits


def test_the_pooled_runs_know_both_robots_and_not_the_third(experiment: tuple[Path, dict]) -> None:
    from jepa_shield.world_model.model import load_run

    out, _ = experiment
    pooled = load_run(out / "runs" / "pooled-seed0")
    assert pooled.trained_embodiments == ("panda", "sawyer")
    assert pooled.cfg.embodiment_conditioning
    assert not load_run(out / "runs" / "pooled-no-erob-seed0").cfg.embodiment_conditioning
    assert load_run(out / "runs" / "own-mobile_manipulator-seed0").trained_embodiments == (
        "mobile_manipulator",
    )


def test_report_has_the_tables(experiment: tuple[Path, dict]) -> None:
    out, summary = experiment
    md = (out / "README.md").read_text()
    assert "## Level 2" in md and "pooled zero-shot" in md and "mobile_manipulator (held out)" in md
    assert md.count("\n| sawyer |") == 1 + 3  # its dataset row; own, pooled, pooled-no-erob
    assert "jepa-shield eval cross-embodiment" in md
    assert (out / "level2_auroc.png").stat().st_size > 0
    saved = json.loads((out / "summary.json").read_text())
    assert len(saved["level2"]) == len(summary["level2"]) == 3 * 2 + 5


def test_level4_jobs_use_the_pooled_model_zero_shot_for_the_held_out_robot(tmp_path: Path) -> None:
    cfg = CrossEmbodimentConfig(data=pairs(["a=/x", "b=/y", "c=/z"]),
                                suites=pairs(["a=mw10", "c=mw10"]), level4_episodes=2)  # fmt: skip
    runs = {"pooled": tmp_path / "p", "own:c": tmp_path / "c"}
    jobs = level4_jobs(cfg, runs, tmp_path)
    assert [(n, label) for n, label, _, _ in jobs] == [
        ("a", "pooled"),
        ("c", "pooled zero-shot"),
        ("c", "own"),
    ]
    _, _, a, _ = jobs[0]
    _, _, c, _ = jobs[1]
    _, _, own, _ = jobs[2]
    assert a.model_run == c.model_run == str(tmp_path / "p") and not a.allow_unseen_embodiments
    assert c.allow_unseen_embodiments and c.configs == ("B1", "B3", "B4", "B5", "B9")
    assert own.model_run == str(tmp_path / "c") and own.configs == ("B4", "B5")
    assert (
        level4_jobs(CrossEmbodimentConfig(data=cfg.data, suites=cfg.suites), runs, tmp_path) == []
    )


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="NAME=VALUE"):
        pairs(["panda"])
    with pytest.raises(ValueError, match="two distinct"):
        CrossEmbodimentConfig(data=pairs(["a=/x"])).validate()
    with pytest.raises(ValueError, match="onboard"):
        CrossEmbodimentConfig(data=pairs(["a=/x", "b=/y"]), onboard="c").validate()
    with pytest.raises(ValueError, match="no dataset"):
        CrossEmbodimentConfig(data=pairs(["a=/x", "b=/y"]), suites=pairs(["q=mw10"])).validate()


@pytest.mark.slow
def test_onboarding_level4_on_metaworld(tmp_path: Path) -> None:
    """Level 4 through the experiment: the held-out sawyer is driven in Meta-World by a model
    pooled on two other robots (zero-shot), and by its own model on the same episodes."""
    (tmp_path / "tiny.yaml").write_text(TINY_CONFIG)
    data = tuple(
        (r, str(write_dataset(tmp_path / r, r))) for r in ("panda", "mobile_manipulator", "sawyer")
    )
    cfg = CrossEmbodimentConfig(data=data, config=str(tmp_path / "tiny.yaml"),
                                suites=pairs(["sawyer=mw10"]), level4_episodes=1,
                                level4_configs=("B1", "B5"), k=4, horizon_s=0.5,
                                max_steps=4)  # fmt: skip
    summary = run_cross_embodiment(cfg, tmp_path / "out")
    runs = {(r["embodiment"], r["model"]): r for r in summary["level4"]}
    assert set(runs) == {("sawyer", "pooled zero-shot"), ("sawyer", "own")}
    zero = runs[("sawyer", "pooled zero-shot")]["rows"]
    assert set(zero) == {"B1", "B5"} and set(runs[("sawyer", "own")]["rows"]) == {"B5"}
    # The pooled model really scored the unseen robot: no step fell back for an unavailable scorer.
    assert zero["B5"]["scorer_degraded_rate"] == 0.0
    assert zero["B5"]["audit_violations"] == 0
    md = (tmp_path / "out" / "README.md").read_text()
    assert "## Level 4" in md and "B5 vs B1 success" in md


def test_finished_runs_are_reused_and_give_the_same_rows(
    experiment: tuple[Path, dict], tmp_path: Path
) -> None:
    out, summary = experiment
    cfg = CrossEmbodimentConfig(**{**summary["config"],
                                   "data": tuple(map(tuple, summary["config"]["data"])),
                                   "runs_dir": str(out / "runs")})  # fmt: skip
    stamps = {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/model.pt")}
    again = run_cross_embodiment(cfg, tmp_path / "again")
    # not retrained
    assert {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/model.pt")} == stamps
    assert not (tmp_path / "again" / "runs").exists()
    assert [r["auroc"] for r in again["level2"]] == [r["auroc"] for r in summary["level2"]]


def test_vary_split_gives_each_seed_its_own_episode_split(experiment: tuple[Path, dict]) -> None:
    from jepa_shield.eval.cross_embodiment import run_config

    _, summary = experiment
    data = tuple(map(tuple, summary["config"]["data"]))
    dirs = [data[0][1]]
    fixed = CrossEmbodimentConfig(data=data, config=summary["config"]["config"])
    varied = CrossEmbodimentConfig(data=data, config=summary["config"]["config"], vary_split=True)
    assert run_config(fixed, {}, 2, dirs).train.split_seed == 0
    rc = run_config(varied, {"model": {"embodiment_conditioning": False}}, 2, dirs)
    assert rc.train.split_seed == 2 and rc.train.seed == 2 and not rc.model.embodiment_conditioning
    assert rc.model.dt == pytest.approx(0.05)  # the data's control period
