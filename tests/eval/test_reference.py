"""`jepa-shield reference` end to end on the toy simulator: every stage, provenance, resume."""

from __future__ import annotations

import json

import pytest

from jepa_shield.data.provenance import checksum
from jepa_shield.eval.reference import PROFILES, run_reference

pytestmark = pytest.mark.slow  # about 1-2 min on 2 cores: collection, pretraining, 2 trainings


def test_reference_runs_every_stage_records_provenance_and_resumes(tmp_path) -> None:
    index = run_reference(tmp_path, "toy", workers=1)
    text = index.read_text()
    assert "jepa-shield reference --out" in text and "git commit" in text
    assert "trained on" in text and "calibrated on" in text
    run = tmp_path / "runs" / "full"
    rec = json.loads((run / "provenance.json").read_text())
    assert rec["checksum"] == checksum(run)  # j_weights.json is covered, and unchanged since
    chosen = json.loads((run / "j_weights.json").read_text())
    assert rec["j_weights"] == chosen["weights"] and chosen["split"] == "val"
    assert "prog" not in json.loads((run / "temperatures.json").read_text())
    l3 = json.loads((tmp_path / "level3" / "summary.json").read_text())
    assert set(l3["latent"]) == {"0.5 s", "1 s", "2 s"}
    assert "within_set_auroc_coll" in l3 or l3["sets"] == 0
    l2 = json.loads((tmp_path / "level2" / "summary.json").read_text())
    assert [r["row"] for r in l2["results"]] == list(PROFILES["toy"].level2_rows)
    before = {p.name: p.stat().st_mtime for p in (tmp_path / ".stages").glob("*.json")}
    run_reference(tmp_path, "toy", workers=1)  # every stage is skipped this time
    assert {p.name: p.stat().st_mtime for p in (tmp_path / ".stages").glob("*.json")} == before
