"""The whole pipeline on the smoke profile: a real (tiny) collected dataset through pretraining,
training, calibration and levels 2, 3 and 4 into one report."""

import csv
import json
import math

import pytest

from jepa_shield.eval.demo import PROFILES, run_demo


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    return out, run_demo(out, "smoke", workers=1)


def test_index_links_every_level(report):
    _, index = report
    text = index.read_text()
    for section in ("## Data", "## Calibration", "## Level 2", "## Level 3", "## Level 4"):
        assert section in text
    assert "(not run)" not in text
    page = (index.parent / "index.html").read_text()  # its self-contained HTML twin
    assert all(f"<h2>{s}</h2>" in page for s in ("Data", "Level 2", "Level 3", "Level 4"))
    assert "data:image/png;base64," in page and "Provenance" in page


def test_level2_report_has_every_row_and_per_example_predictions(report):
    out, _ = report
    rows = list(csv.reader(open(out / "level2" / "table.csv")))
    assert [r[0] for r in rows[1:]] == list(PROFILES["smoke"].level2_rows)
    preds = list(csv.DictReader(open(out / "level2" / "predictions.csv")))
    assert preds and {p["split"] for p in preds} == {"val", "test"}
    assert all(0.0 <= float(p["p_calibrated"]) <= 1.0 for p in preds)
    assert (out / "level2" / "reliability.png").stat().st_size > 0


def test_level3_reports_latent_error_per_horizon(report):
    out, _ = report
    summary = json.loads((out / "level3" / "summary.json").read_text())
    assert set(summary["latent_error"]) == {"0.5 s", "1 s", "2 s"}
    # nan where no test window's horizon lies inside its (12-step) episode
    assert summary["latent_error"]["0.5 s"] >= 0
    assert all(v >= 0 or math.isnan(v) for v in summary["latent_error"].values())


def test_level4_audit_is_clean_and_a_rerun_resumes(report):
    out, _ = report
    summary = json.loads((out / "level4" / "summary.json").read_text())
    assert sum(r["audit_violations"] for r in summary["rows"].values()) == 0
    marks = sorted(p.stem for p in (out / ".stages").glob("*.json"))
    assert "level4" in marks and "collect" in marks
    assert run_demo(out, "smoke", workers=1).exists()  # every stage is skipped this time


def test_level4_runs_on_held_out_episodes_and_says_which(report):
    out, _ = report
    text = (out / "level4" / "README.md").read_text()
    assert "Episodes: range `eval`, per-task indices 300000..300000" in text
    assert "none of these episodes is one it saw (checked)" in text
    assert "DINOv2 architecture, untrained" in text
    assert "Model (b7_run)" in text and "B7's goal images" in text  # its own run, its goals' source
    rec = json.loads((out / "runs" / "full" / "provenance.json").read_text())
    assert set(rec) >= {"trained", "selected", "calibrated", "j_weights", "checksum"}
    seen = {
        e["index"]
        for role in ("trained", "selected", "calibrated")
        for eps in rec[role].values()
        for e in eps
    }
    assert seen and max(seen) < 100_000  # all in the train range
