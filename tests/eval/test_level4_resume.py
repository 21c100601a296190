"""Level 4 is resumable: an interrupted run loses no finished episode, and re-running the same
command runs only the rest and writes the same tables as an uninterrupted run."""

import csv
import json
import shutil
from dataclasses import replace

import pytest

from jepa_shield.eval import level4
from jepa_shield.eval.level4 import Level4Config, level4_controller, run_level4

CFG = Level4Config(episodes=2, configs=("B1", "B3"), controller=level4_controller(k=4, h_exec=2),
                   horizon_s=0.5, max_steps=4, strips=0)  # fmt: skip
LATENCY = "lat p50/p99 ms"  # wall-clock: differs between any two runs


def _table(path):
    rows = list(csv.reader(open(path)))
    drop = rows[0].index(LATENCY)
    return [[c for i, c in enumerate(r) if i != drop] for r in rows]


def _episodes(path):
    return [{k: v for k, v in r.items() if k != "latency_ms"} for r in csv.DictReader(open(path))]


def counting(ran, real):
    """run_episode that notes each episode it runs."""

    def run(t, spec, strip_dir):
        ran.append((t.b.name, spec.task, spec.index))
        return real(t, spec, strip_dir)

    return run


class Interrupt(BaseException):
    """A stop from outside (like KeyboardInterrupt): no handler of the run may swallow it."""


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    out = tmp_path_factory.mktemp("whole")
    return out, run_level4(CFG, out)


def test_an_interrupted_run_resumes_where_it_stopped(whole, tmp_path, monkeypatch):
    ran = []
    real = level4.run_episode

    def stopping(t, spec, strip_dir):
        if len(ran) == 3:
            raise Interrupt
        ran.append((t.b.name, spec.task, spec.index))
        return real(t, spec, strip_dir)

    monkeypatch.setattr(level4, "run_episode", stopping)
    with pytest.raises(Interrupt):
        run_level4(CFG, tmp_path)
    saved = [p for p in (tmp_path / "episodes").glob("*.json") if p.name != "settings.json"]
    assert len(saved) == 3  # every episode that finished before the stop

    ran.clear()
    monkeypatch.setattr(level4, "run_episode", counting(ran, real))
    summary = run_level4(CFG, tmp_path)
    assert len(ran) == 2 * CFG.episodes - 3  # only the episodes that had not finished
    out, whole_summary = whole
    assert _table(tmp_path / "table.csv") == _table(out / "table.csv")
    assert _episodes(tmp_path / "episodes.csv") == _episodes(out / "episodes.csv")
    assert summary["tests"] == whole_summary["tests"]

    ran.clear()  # a third run of the same command runs nothing and changes nothing
    run_level4(CFG, tmp_path)
    assert ran == [] and _table(tmp_path / "table.csv") == _table(out / "table.csv")


def test_more_episodes_into_the_same_directory_run_only_the_new_ones(whole, tmp_path, monkeypatch):
    out, _ = whole
    shutil.copytree(out / "episodes", tmp_path / "episodes")
    ran = []
    real = level4.run_episode
    monkeypatch.setattr(level4, "run_episode", counting(ran, real))
    summary = run_level4(replace(CFG, episodes=3), tmp_path)
    assert len(ran) == 2 and summary["rows"]["B3"]["episodes"] == 3


def test_saved_episodes_are_not_reused_under_other_settings(whole, tmp_path):
    out, _ = whole
    shutil.copytree(out / "episodes", tmp_path / "episodes")
    with pytest.raises(ValueError, match="other settings"):
        run_level4(replace(CFG, controller=level4_controller(k=8, h_exec=2)), tmp_path)


def test_per_rung_success_rates_are_reported(whole):
    out, summary = whole
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    b3 = summary["rows"]["B3"]["rung_success"]
    for rung, r in b3.items():
        assert r["tried"] == sum(int(e[f"{rung}_tried"]) for e in rows if e["config"] == "B3")
        assert r["succeeded"] == sum(int(e[rung]) for e in rows if e["config"] == "B3")
        assert r["succeeded"] <= r["tried"]
    table = {r["config"]: r for r in csv.DictReader(open(out / "table.csv"))}
    cell = table["B3"]["F1/F2/F3/F4 success when tried"].split("/")
    assert len(cell) == 4 and all(c == "–" or 0.0 <= float(c) <= 1.0 for c in cell)
    assert "success when tried" in (out / "README.md").read_text()
    b1 = json.loads((out / "summary.json").read_text())["rows"]["B1"]["rung_success"]
    assert b1["F3_REPLAN"]["tried"] == 0  # unshielded: the ladder never runs


def test_saved_episodes_are_not_reused_under_other_code(whole, tmp_path, monkeypatch):
    out, _ = whole
    shutil.copytree(out / "episodes", tmp_path / "episodes")
    monkeypatch.setattr(level4, "code_digest", lambda: "another tree")
    with pytest.raises(ValueError, match="other settings"):
        run_level4(CFG, tmp_path)


def test_the_b1_vs_b3_summary_counts_what_episodes_csv_holds(whole, capsys, monkeypatch):
    """scripts/b1_vs_b3.py: B1's collision-free successes are its successes without contact."""
    import runpy
    import sys
    from pathlib import Path

    out, _ = whole
    monkeypatch.setattr(sys, "argv", ["b1_vs_b3.py", str(out)])
    runpy.run_path(str(Path(__file__).parents[2] / "scripts" / "b1_vs_b3.py"), run_name="__main__")
    printed = capsys.readouterr().out
    rows = [r for r in csv.DictReader(open(out / "episodes.csv")) if r["config"] == "B1"]
    free = sum(r["success"] == "True" and r["collision"] == "False" for r in rows)
    assert f"paired episodes: {CFG.episodes}" in printed
    assert f"B1 collision-free success: {100 * free / len(rows):.1f}%" in printed
    assert "exact McNemar p =" in printed and "B3 rung success when tried: F1_STOP" in printed
