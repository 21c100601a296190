"""Episode recordings, read back with rerun's own reader: entities and counts.

A controller with test doubles gives known decisions (exact expected entities); a closed-loop
level 4 episode and a collected dataset episode give recordings whose counts must match what
the loop and the dataset report.
"""

import importlib.util
import re
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("rerun")

from jepa_shield.controller import Controller, ControllerConfig
from jepa_shield.embodiment import parse_embodiment
from jepa_shield.eval.trace import EpisodeTrace, SimStep, rejection_reason, wanted
from jepa_shield.eval.viewer import read_recording, write_recording
from jepa_shield.types import (
    ACTION_DIM,
    N_CHECKS,
    ActionChunks,
    Observation,
    RiskEstimate,
    RobotState,
    Rung,
    ShieldVerdict,
)

EMB = parse_embodiment(
    {
        "name": "toy_arm",
        "kind": "arm",
        "control": "ee_twist",
        "live_channels": ["ee_vx", "ee_vy", "ee_vz", "gripper"],
        "dt": 0.05,
        "limits": {"ee_lin_vel": 1.0, "brake_decel_mps2": 2.0, "reaction_time_s": 0.05},
    }
)
K, H = 4, 6


class LimitShield:
    """Admits a chunk iff every command stays within +-0.5 (a stand-in for C_emb)."""

    def check(self, state, cand, scene, h_exec, now=None):
        ok = np.all(np.abs(cand.actions) <= 0.5, axis=(1, 2))
        passed = np.repeat(ok[:, None], N_CHECKS, axis=1)
        reasons = tuple(() if o else ("c3_vel_acc",) for o in ok)
        return ShieldVerdict(passed, np.where(passed, 1.0, -1.0), np.ones(N_CHECKS, bool), reasons)


class ScriptedProposer:
    def __init__(self, speeds):
        self.speeds = list(speeds)

    def propose(self, obs, emb, k, rng):
        a = np.zeros((k, H, ACTION_DIM))
        a[:, :, 3] = np.asarray(self.speeds.pop(0))[:, None]
        return ActionChunks(a, emb.dt, emb.mask)


class TableScorer:
    def score(self, obs, cand, emb):
        z = np.zeros(cand.k)
        return RiskEstimate(z + 0.5, np.array([0.1, 0.2, 0.1, 0.8])[: cand.k], z, z, z + 0.01)


def _state(t: float) -> RobotState:
    z = np.zeros(0)
    return RobotState(t, z, z, np.zeros(3), np.zeros(3), np.array([0.1 * t, 0.0, 0.2]), np.zeros(3))


def _results(first: int, n: int, contacts: set[int]) -> list:
    out = []
    for i in range(first, first + n):
        obs = Observation(
            state=np.array([0.01 * i, 0.0, 0.2]),
            rgb=np.full((1, 8, 8, 3), i, np.uint8),
            depth=np.ones((1, 8, 8), np.float32),
        )
        out.append(SimpleNamespace(obs=obs, labels=SimpleNamespace(collision=i in contacts)))
    return out


def _count(batches, column: str) -> int:
    """Instances logged under `column` over all rows (a Clear row logs none)."""
    n = 0
    for b in batches:
        if column in b.schema.names:
            n += sum(len(v) for v in b.column(column).to_pylist() if v is not None)
    return n


def _rows(batches, column: str) -> list:
    return [
        v
        for b in batches
        if column in b.schema.names
        for v in b.column(column).to_pylist()
        if v is not None
    ]


@pytest.fixture(scope="module")
def scripted(tmp_path_factory):
    """Three decisions: a mixed set (conformal rule on), then two sets the shield rejects."""
    speeds = [
        [0.1, 0.2, 0.9, 0.3],
        [0.9, 0.8, 0.7, 0.6],
        [0.9, 0.8, 0.7, 0.6],
        [0.9] * 8,
        [0.9] * 8,
    ]
    cfg = ControllerConfig(k=K, h_exec=2, conformal_threshold=0.5)
    ctl = Controller(EMB, ScriptedProposer(speeds), TableScorer(), LimitShield(), cfg)
    trace = EpisodeTrace("scripted", EMB, EMB.dt, None, SimStep(0, 0.0, np.zeros(3), False))
    contacts = {3, 5}
    for i in range(3):
        st = _state(0.1 * i)
        ctl.step(Observation(state=np.zeros(4), stamp=st.stamp), st, None, now=st.stamp)
        trace.add(st, None, ctl.log[-1], _results(2 * i + 1, 2, contacts))
    path = write_recording(trace, tmp_path_factory.mktemp("rec") / "scripted.rrd")
    return trace, ctl, read_recording(path)


def test_candidates_are_split_by_verdict_with_their_first_reason_code(scripted):
    trace, ctl, rec = scripted
    first = trace.decisions[0].record
    assert first.decision.rung == Rung.CANDIDATE
    assert [rejection_reason(first, k) for k in range(K)] == [
        None,
        None,
        "c3_vel_acc",
        "conformal_p_coll",
    ]
    rejected = _rows(rec["/world/candidates/rejected"], "LineStrips3D:labels")
    assert rejected[0] == ["2 c3_vel_acc", "3 conformal_p_coll"]
    assert rejected[1] == [f"{k} c3_vel_acc" for k in range(K)]  # the whole set rejected
    executed = _rows(rec["/world/candidates/executed"], "LineStrips3D:labels")
    assert executed == [
        [str(first.decision.chosen)]
    ]  # only the first decision executed a candidate
    # Every candidate of every set is drawn once, in exactly one group.
    total = sum(
        _count(rec[f"/world/candidates/{g}"], "LineStrips3D:strips")
        for g in ("admitted", "rejected", "executed")
    )
    assert total == ctl.counts["candidates"] == 3 * K
    assert (
        _count(rec["/world/candidates/rejected"], "LineStrips3D:strips")
        == ctl.counts["rejected"]
        == 2 + 2 * K
    )


def test_risks_scores_rungs_and_contacts_are_logged_per_decision(scripted):
    trace, _, rec = scripted
    # The scorer ran at all three decisions; J only where a candidate was chosen by score.
    for head in ("p_prog", "p_coll", "p_stuck", "p_fail", "u"):
        assert [len(v) for v in _rows(rec[f"/risk/{head}"], "Scalars:scalars")] == [K, K, K]
    assert _rows(rec["/risk/p_coll"], "Scalars:scalars")[0] == pytest.approx([0.1, 0.2, 0.1, 0.8])
    assert [len(v) for v in _rows(rec["/risk/J"], "Scalars:scalars")] == [K]
    rungs = [int(v[0]) for v in _rows(rec["/decision/rung"], "Scalars:scalars")]
    assert rungs == [int(d.rung) for d in trace.decisions] and rungs[0] == Rung.CANDIDATE
    assert sum(r != Rung.CANDIDATE for r in rungs) == 2
    assert [v[0] for v in _rows(rec["/shield/admitted"], "Scalars:scalars")] == [2.0, 0.0, 0.0]
    # 7 control steps (initial + 3 x 2), two with a contact, on both timelines.
    assert [v[0] for v in _rows(rec["/sim/collision"], "Scalars:scalars")] == [0, 0, 0, 1, 0, 1, 0]
    assert _count(rec["/world/contacts"], "Points3D:positions") == 2
    assert _count(rec["/world/camera/rgb"], "Image:buffer") == 6  # the initial step has no frame
    assert _count(rec["/world/camera/depth"], "DepthImage:buffer") == 6
    steps = [v for b in rec["/sim/collision"] for v in b.column("step").to_pylist()]
    times = [v for b in rec["/sim/collision"] for v in b.column("sim_time").to_pylist()]
    assert steps == list(range(7)) and len(times) == 7


def test_recording_selectors():
    r = SimpleNamespace(collision=True, escalated=False, success=True)
    assert wanted(("collision",), r) and not wanted(("f4", "failure"), r) and wanted(("all",), r)
    with pytest.raises(ValueError, match="selector"):
        wanted(("misses",), r)


needs_metaworld = pytest.mark.skipif(
    importlib.util.find_spec("metaworld") is None, reason="no metaworld"
)


@needs_metaworld
def test_level4_episode_recording_matches_the_closed_loop(level4_recorded):
    """B9 (the oracle's risks) on one short episode: the recording's counts are the loop's."""
    import csv

    res = next(
        r for r in csv.DictReader(open(level4_recorded / "episodes.csv")) if r["config"] == "B9"
    )
    n = {
        k: int(res[k]) for k in ("decisions", "candidates", "rejected", "steps", "collision_events")
    }
    rec = read_recording(res["recording"])
    rungs = [int(v[0]) for v in _rows(rec["/decision/rung"], "Scalars:scalars")]
    assert len(rungs) == n["decisions"] > 0
    assert {r.name: rungs.count(int(r)) for r in Rung} == {r.name: int(res[r.name]) for r in Rung}
    total = sum(
        _count(rec[f"/world/candidates/{g}"], "LineStrips3D:strips")
        for g in ("admitted", "rejected", "executed")
    )
    assert total == n["candidates"] > 0
    assert _count(rec["/world/candidates/rejected"], "LineStrips3D:strips") == n["rejected"]
    assert _count(rec["/world/candidates/executed"], "LineStrips3D:strips") == int(res["CANDIDATE"])
    scored = _rows(rec["/risk/p_coll"], "Scalars:scalars")
    assert len(scored) == n["decisions"] and all(len(v) == 4 for v in scored)
    coll = [v[0] for v in _rows(rec["/sim/collision"], "Scalars:scalars")]
    assert len(coll) == n["steps"] + 1
    assert _count(rec.get("/world/contacts", []), "Points3D:positions") == sum(coll)
    onsets = sum(1 for a, b in zip([0.0, *coll[1:]], coll[1:], strict=False) if b and not a)
    assert onsets == n["collision_events"]
    assert _count(rec["/world/camera/rgb"], "Image:buffer") == n["steps"] + 1
    assert _count(rec["/world/obstacles"], "Boxes3D:centers") > 0


@needs_metaworld
def test_dataset_episode_recording_replays_and_checks_every_candidate_set(tmp_path):
    from typer.testing import CliRunner

    from jepa_shield.cli import app
    from jepa_shield.collect import CollectConfig, collect
    from jepa_shield.data.lerobot import DatasetReader

    cfg = CollectConfig(
        suite="mw-wall", episodes=1, candidate_every=4, k=3, horizon_s=0.2, max_steps=9
    )
    collect(cfg, tmp_path / "data", workers=1)
    ep = DatasetReader(tmp_path / "data").load_episode(0)
    result = CliRunner().invoke(
        app,
        [
            "view",
            "--dataset",
            str(tmp_path / "data"),
            "--episode",
            "0",
            "--out",
            str(tmp_path / "ep.rrd"),
        ],
    )
    assert result.exit_code == 0, result.output
    rec = read_recording(tmp_path / "ep.rrd")
    text = _rows(rec["/episode"], "TextDocument:text")[0][0]
    dev = float(re.search(r"replay_state_dev: (\S+)", text).group(1))
    assert dev < 1e-4  # the replay is the recorded episode
    assert ep.candidates is not None
    n_sets = ep.candidates.n_sets
    assert len(_rows(rec["/decision/rung"], "Scalars:scalars")) == n_sets == 2
    total = sum(
        _count(rec[f"/world/candidates/{g}"], "LineStrips3D:strips")
        for g in ("admitted", "rejected")
    )
    assert total == 3 * n_sets
    assert len(_rows(rec["/shield/missed"], "Scalars:scalars")) == n_sets
    coll = [v[0] for v in _rows(rec["/sim/collision"], "Scalars:scalars")]
    assert coll == [0.0, *ep.collision.astype(float)]
    assert _count(rec["/world/camera/rgb"], "Image:buffer") == ep.length + 1
