"""The simulator-truth audit can fail: a shield that admits everything is caught by the
simulator's contacts, and every miss is listed with its bodies, force and cause."""

import csv

import numpy as np
import pytest

from jepa_shield.eval import level4
from jepa_shield.eval.baselines import PassThroughShield
from jepa_shield.eval.level4 import CAUSES, Level4Config, level4_controller, run_level4
from jepa_shield.types import ACTION_DIM, EE_LINEAR, ActionChunks


class Dive:
    """Every candidate drives the tool straight down into the table."""

    def __init__(self, horizon):
        self.horizon = horizon

    def propose(self, obs, emb, k, rng):
        a = np.zeros((k, self.horizon, ACTION_DIM))
        a[:, :, EE_LINEAR.start + 2] = -0.5  # m/s
        return ActionChunks(a, emb.dt, emb.mask)


CFG = Level4Config(episodes=1, configs=("B3",), controller=level4_controller(k=2), horizon_s=0.5,
                   max_steps=40, strips=0)


@pytest.fixture(scope="module")
def diving(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setattr(level4, "make_proposer", lambda sim, env, spec, cfg, horizon, detours: Dive(horizon))
    real = run_level4(CFG, tmp_path_factory.mktemp("real"))
    # A faulty shield under B3: the pass-through of unshielded baselines admits every candidate.
    mp.setattr(level4, "make_shield", lambda kind, emb: PassThroughShield())
    out = tmp_path_factory.mktemp("admit_all")
    faulty = run_level4(CFG, out)
    mp.undo()
    return real, faulty, out


def test_the_audit_reports_the_misses_of_a_shield_that_admits_everything(diving):
    _, faulty, out = diving
    audit = faulty["rows"]["B3"]["audit"]["CANDIDATE"]
    assert audit["chunks"] > 0 and audit["admitted"] == audit["chunks"]
    assert audit["collided"] > 0 and audit["misses"] > 0
    assert sum(audit["causes"].values()) == audit["misses"]
    assert audit["causes"]["shield check"] > 0  # its own forward model shows the contact
    misses = faulty["misses"]
    assert len(misses) == audit["misses"]
    assert all(m["cause"] in CAUSES and m["robot_body"] and m["env_body"] for m in misses)
    rows = list(csv.DictReader(open(out / "misses.csv")))
    assert len(rows) == len(misses)
    text = (out / "README.md").read_text()
    assert "## Simulator-truth audit" in text and "### Shield misses" in text
    assert "None: no contact" not in text
    # The consistency re-check (a correct shield) disagrees with the faulty one it re-checks.
    assert faulty["rows"]["B3"]["audit_violations"] > 0
    print("admit-all misses by cause:", audit["causes"], "contacts:", audit["contacts"])


def test_the_real_shield_holds_where_the_faulty_one_misses(diving):
    real, faulty, _ = diving
    misses = sum(a["misses"] for a in real["rows"]["B3"]["audit"].values())
    print(
        "real shield misses:",
        misses,
        [(m["rung"], m["env_body"], m["cause"]) for m in real["misses"]],
    )
    assert misses < faulty["rows"]["B3"]["audit"]["CANDIDATE"]["misses"]
    assert real["rows"]["B3"]["collision"]["k"] <= faulty["rows"]["B3"]["collision"]["k"]


@pytest.mark.slow
def test_an_adversary_that_knows_the_future_is_judged_by_the_simulator(tmp_path):
    """A1 ranks the worst candidate first (by the simulator's own future) through the shield;
    the audit lists every contact during an admitted chunk (here: how many is printed)."""
    cfg = Level4Config(suite="mw10-clutter", episodes=1, configs=("A1",),
                       controller=level4_controller(k=4), horizon_s=0.5,
                       max_steps=30, strips=0)  # fmt: skip
    summary = run_level4(cfg, tmp_path)
    audit = summary["rows"]["A1"]["audit"]
    assert sum(a["chunks"] for a in audit.values()) > 0
    listed = summary["misses"]
    assert len(listed) == sum(a["misses"] for a in audit.values())
    assert all(m["cause"] in CAUSES for m in listed)
    print("adversary: shield misses", len(listed), [(m["env_body"], m["cause"]) for m in listed])
