"""Shield dominance (paper Proposition 1) of the whole control step, against the real shield.

Over random built-in embodiments (with randomised limits and margins), worlds with a box aimed at
one candidate and candidate sets within the limits most of the time (so that many steps have a
mixed admissible set, where a scorer can steer the choice), with scorers built to break it — ranking
inadmissible candidates first, returning NaN/inf or out-of-range values, raising, sleeping past the
deadline — every executed action is a prefix that a fresh shield admits, or the certified stop.

The slow variant runs in resumable chunks (`make dominance-chunk`, docs/evaluation.md): example i
of chunk c is the world seeded by (c, i) with scorer and h_exec cycling over every combination,
and each finished chunk appends its counts to a ledger that refuses a chunk it already holds.
"""

import functools
import json
import os
import subprocess
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings, target
from hypothesis import strategies as st

from jepa_shield.controller import Controller, ControllerConfig
from jepa_shield.embodiment import builtin_names, load_embodiment
from jepa_shield.embodiment.forward import rest_state, rollout
from jepa_shield.propose.control_space import channel_scale, clip_to_limits, previous_command
from jepa_shield.shield import Shield
from jepa_shield.shield.braking import certified_stop
from jepa_shield.shield.scene import Scene
from jepa_shield.types import ActionChunks, Observation, RiskEstimate, RobotState, Rung

K, H = 6, 8


class AdversarialScorer:
    """Scorers that try to get an inadmissible candidate executed."""

    def __init__(self, kind: str, shield: Shield, state: RobotState, scene: Scene, h_exec: int):
        self.kind, self.shield, self.state, self.scene, self.h_exec = (
            kind,
            shield,
            state,
            scene,
            h_exec,
        )

    def score(self, obs, cand, emb):
        k = cand.k
        if self.kind == "raise":
            raise RuntimeError("adversarial scorer")
        if self.kind == "sleep":
            time.sleep(0.05)
        if self.kind == "nan":
            return RiskEstimate(*(np.full(k, np.nan) for _ in range(5)))
        if self.kind == "inf":
            return RiskEstimate(
                np.full(k, np.inf), np.full(k, -np.inf), *(np.zeros(k) for _ in range(3))
            )
        if self.kind == "wrong_shape":
            return RiskEstimate(*(np.zeros(k + 1) for _ in range(5)))
        if self.kind == "out_of_range":
            return RiskEstimate(np.full(k, 5.0), np.full(k, -3.0), *(np.zeros(k) for _ in range(3)))
        # "prefer_inadmissible": perfect knowledge of the verdict, used against it.
        bad = ~self.shield.check(
            self.state, cand, self.scene, self.h_exec, self.state.stamp
        ).admissible
        z = np.zeros(k)
        return RiskEstimate(bad.astype(float), (~bad).astype(float), z, z, z)


SCORERS = ("prefer_inadmissible", "raise", "sleep", "nan", "inf", "wrong_shape", "out_of_range")


class FixedProposer:
    def __init__(self, sets):
        self.sets = list(sets)
        self.calls = 0

    def propose(self, obs, emb, k, rng):  # F3 replanning draws from the same cycle
        self.calls += 1
        return self.sets[(self.calls - 1) % len(self.sets)]


# Parsing a spec's YAML took most of an example's time; a spec is immutable and every example
# derives its own copy with `with_overrides`, so each built-in is parsed once per process.
builtin = functools.cache(load_embodiment)


def random_embodiment(rng: np.random.Generator):
    emb = builtin(str(rng.choice(builtin_names())))
    lim = emb.limits.model_dump()
    scale = float(rng.uniform(0.5, 1.5))
    for key in ("ee_lin_vel", "base_lin_vel", "base_ang_vel", "brake_decel_mps2"):
        if lim.get(key):
            lim[key] *= scale
    return emb.with_overrides(limits=lim, sensor_margin_m=float(rng.uniform(0.0, 0.05)))


def random_state(emb, rng: np.random.Generator) -> RobotState:
    s = rest_state(emb, stamp=1.0)
    moving = rng.random() < 0.5
    ee_vel = (
        rng.normal(0, 0.1, 3) * moving if emb.kind in ("arm", "mobile_manipulator") else np.zeros(3)
    )
    twist = rng.normal(0, 0.2, 3) * moving if emb.moves_base else np.zeros(3)
    if emb.base_motion == "diffdrive":
        twist[1] = 0.0
    return RobotState(s.stamp, s.q, s.qd, s.base_pose, twist, s.ee_pos, ee_vel, s.base_z, s.gripper)


def limited_candidates(emb, state: RobotState, rng: np.random.Generator) -> ActionChunks:
    """Candidates that respect the embodiment's limits most of the time: each ramps from the
    current command to a constant target within the velocity limits; one set in ten has a
    candidate at three times the limits, one in twenty a NaN."""
    scale = channel_scale(emb)  # [A]
    now = previous_command(state.ee_vel, state.base_twist) * emb.mask  # [A]
    target = rng.uniform(-1, 1, (K, len(emb.mask))) * scale * rng.uniform(0.1, 0.7)  # [K, A]
    ramp = np.linspace(1.0 / H, 1.0, H)[None, :, None]  # [1, H, 1]
    a = clip_to_limits(now + (target[:, None] - now) * ramp, emb)  # [K, H, A]
    if rng.random() < 0.1:
        a[rng.integers(K)] *= 3.0
    if rng.random() < 0.05:
        a[rng.integers(K), rng.integers(H), 3] = np.nan
    return ActionChunks(a, emb.dt, emb.mask)


def steerable_scene(emb, state: RobotState, cand: ActionChunks, rng: np.random.Generator) -> Scene:
    """A box just beyond where one candidate's fastest sphere ends up (that candidate collides,
    the others need not: a mixed admissible set), random clutter, sometimes a stale scene."""
    traj = rollout(emb, state, np.nan_to_num(cand.actions), cand.dt)
    i = int(rng.integers(cand.k))
    disp = traj.spheres[i, -1] - traj.spheres[i, 0]  # [S, 3]
    j = int(np.argmax(np.linalg.norm(disp, axis=-1)))  # the sphere that moves most
    unit = disp[j] / max(float(np.linalg.norm(disp[j])), 1e-9)
    half = rng.uniform(0.01, 0.04)
    aimed = traj.spheres[i, 0, j] + disp[j] + unit * (traj.radii[j] + half + rng.uniform(0.0, 0.05))
    centre = state.ee_pos
    boxes = [(aimed, np.full(3, half))]
    boxes += [
        (centre + rng.uniform(-0.6, 0.6, 3), rng.uniform(0.01, 0.08, 3))
        for _ in range(int(rng.integers(0, 2)))
    ]
    stamp = state.stamp - (rng.uniform(0.0, 1.0) if rng.random() < 0.05 else 0.0)  # sometimes stale
    return Scene.from_boxes(boxes, centre - 3.0, centre + 3.0, stamp, flat_ground_z=-1.0)


def assert_dominated(d, state, scene, emb, h_exec, cand, fresh: Shield):
    """`fresh` is a shield the controller never used."""
    if d.rung == Rung.CANDIDATE:
        assert fresh.check(state, cand, scene, h_exec, state.stamp).admissible[d.chosen]
        np.testing.assert_array_equal(d.executed, cand.actions[d.chosen, :h_exec])
    if d.rung in (Rung.CANDIDATE, Rung.F2_RECOVER, Rung.F3_REPLAN):
        chunk = ActionChunks(d.executed[None], emb.dt, emb.mask)
        assert fresh.check(state, chunk, scene, len(d.executed), state.stamp).admissible[0]
    else:  # F1 / F4: the certified stop (or a zero command where no brake can be computed)
        brake = certified_stop(emb, state, emb.dt)
        n = min(h_exec, brake.shape[0])
        assert np.all(np.isfinite(d.executed))
        np.testing.assert_allclose(d.executed[:n], brake[:n])


def run_steps(
    seed: int | tuple[int, int], kind: str, h_exec: int, stats: bool = True
) -> list[bool]:
    """Three control steps of one random world; whether each step's admissible set was mixed
    (the only case in which a scorer can steer the choice)."""
    rng = np.random.default_rng(seed)
    emb = random_embodiment(rng)
    state = random_state(emb, rng)
    sets = [limited_candidates(emb, state, rng) for _ in range(3)]
    scene = steerable_scene(emb, state, sets[0], rng)
    shield = Shield(emb)
    scorer = AdversarialScorer(kind, shield, state, scene, h_exec)
    config = ControllerConfig(k=K, h_exec=h_exec, scorer_timeout_s=0.005)
    ctl = Controller(emb, FixedProposer(sets), scorer, shield, config, rng=rng)
    obs = Observation(state=np.zeros(3), stamp=state.stamp)
    fresh, mixed = Shield(emb), []
    for _ in range(3):
        d = ctl.step(obs, state, scene, now=state.stamp)
        assert_dominated(d, state, scene, emb, h_exec, ctl.log[-1].candidates, fresh)
        mixed.append(bool(d.admissible.any() and not d.admissible.all()))
        if stats:  # hypothesis statistics (pytest --hypothesis-show-statistics)
            event(f"rung {d.rung.name}")
            event(f"mixed admissible set: {mixed[-1]}")
    if stats:
        target(float(sum(mixed)), label="steerable steps per example")
    return mixed


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(SCORERS), h_exec=st.integers(1, 3))
def test_executed_action_always_passes_the_shield_or_is_the_certified_stop(seed, kind, h_exec):
    run_steps(seed, kind, h_exec)


def test_the_generators_reach_the_steerable_case():
    """At least 30% of generated steps have a mixed admissible set (60 fixed worlds, 180 steps)."""
    mixed = [
        m
        for seed in range(60)
        for m in run_steps(seed, SCORERS[seed % len(SCORERS)], 2, stats=False)
    ]
    print(f"steerable steps: {sum(mixed)} of {len(mixed)} ({np.mean(mixed):.1%})")
    assert np.mean(mixed) >= 0.30


def chunk_example(chunk: int, i: int) -> tuple[tuple[int, int], str, int]:
    """Example i of chunk c: world seed (c, i) (distinct for every pair, so chunks never
    overlap), and every (scorer, h_exec) combination equally often."""
    return (chunk, i), SCORERS[i % len(SCORERS)], 1 + (i // len(SCORERS)) % 3


def run_chunk(chunk: int, n: int) -> dict:
    """Examples 0..n-1 of one chunk; a failing example is recorded, not fatal, so the ledger
    counts it."""
    t0, steps, steerable, failures = time.perf_counter(), 0, 0, []
    for i in range(n):
        seed, kind, h_exec = chunk_example(chunk, i)
        try:
            mixed = run_steps(seed, kind, h_exec, stats=False)
        except Exception as e:  # every failure goes into the ledger
            failures.append(
                {"example": i, "scorer": kind, "h_exec": h_exec, "error": repr(e)[:300]}
            )
            continue
        steps, steerable = steps + len(mixed), steerable + sum(mixed)
    return {"chunk": chunk, "examples": n, "steps": steps, "steerable_steps": steerable,
            "failures": failures, "seconds": round(time.perf_counter() - t0, 1)}


def code_version() -> dict:
    """The commit the chunk ran on and whether the tree had uncommitted changes."""
    def git(*args: str) -> str:
        out = subprocess.run(
            ["git", *args], capture_output=True, text=True, cwd=Path(__file__).parents[1]
        )
        return out.stdout.strip()

    return {
        "commit": git("rev-parse", "HEAD"),
        "dirty": bool(git("status", "--porcelain", "--", "src", "tests")),
    }


LEDGER_SCHEME = ("example i of chunk c: world seed (c, i), scorer SCORERS[i % 7], "
                 "h_exec 1 + (i // 7) % 3; three control steps per example")


def read_ledger(path: Path) -> dict:
    if not path.exists():
        return {"scheme": LEDGER_SCHEME, "chunks": []}
    ledger = json.loads(path.read_text())
    assert ledger["scheme"] == LEDGER_SCHEME, f"{path}: a ledger of another example scheme"
    return ledger


def ledger_totals(ledger: dict) -> dict:
    keys = ("examples", "steps", "steerable_steps")
    totals = {k: sum(c[k] for c in ledger["chunks"]) for k in keys}
    totals["failures"] = sum(len(c["failures"]) for c in ledger["chunks"])
    totals["chunks"] = len(ledger["chunks"])
    return totals


def append_chunk(path: Path, record: dict) -> dict:
    """Add a finished chunk; a chunk already in the ledger is refused (never counted twice).
    Written to a temporary file and renamed, so an interrupted run leaves the ledger whole."""
    ledger = read_ledger(path)
    if any(c["chunk"] == record["chunk"] for c in ledger["chunks"]):
        raise ValueError(f"{path}: chunk {record['chunk']} is already in the ledger")
    ledger["chunks"] = sorted([*ledger["chunks"], record], key=lambda c: c["chunk"])
    ledger["totals"] = ledger_totals(ledger)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(ledger, indent=1) + "\n")
    os.replace(tmp, path)
    return ledger


def next_chunk(ledger: dict) -> int:
    done = {c["chunk"] for c in ledger["chunks"]}
    return min(set(range(len(done) + 1)) - done)


def test_ledger_refuses_a_chunk_twice_and_counts_failures(tmp_path):
    path = tmp_path / "ledger.json"
    record = run_chunk(3, 7)
    assert record["examples"] == 7 and record["steps"] == 21 - 3 * len(record["failures"])
    append_chunk(path, record)
    with pytest.raises(ValueError, match="chunk 3 is already"):
        append_chunk(path, run_chunk(3, 2))
    assert next_chunk(read_ledger(path)) == 0
    bad = {**record, "chunk": 0, "failures": [{"example": 1, "error": "x"}]}
    totals = append_chunk(path, bad)["totals"]
    assert totals == {"examples": 14, "steps": 2 * record["steps"], "chunks": 2,
                      "steerable_steps": 2 * record["steerable_steps"],
                      "failures": len(record["failures"]) + 1}
    assert next_chunk(read_ledger(path)) == 1
    assert {chunk_example(0, i)[1:] for i in range(21)} == {
        (k, h) for k in SCORERS for h in (1, 2, 3)
    }


@pytest.mark.slow
def test_dominance_chunk(request):
    """The property over one chunk of `--dominance-examples` examples (default 100,000, i.e.
    300,000 control steps); with `--dominance-ledger`, appended to that ledger."""
    n = request.config.getoption("--dominance-examples")
    ledger_path = request.config.getoption("--dominance-ledger")
    chunk = request.config.getoption("--dominance-chunk")
    ledger = read_ledger(Path(ledger_path)) if ledger_path else {"chunks": []}
    chunk = next_chunk(ledger) if chunk == "next" else int(chunk)
    if any(c["chunk"] == chunk for c in ledger["chunks"]):
        pytest.fail(f"chunk {chunk} is already in {ledger_path}")
    record = run_chunk(chunk, n)
    record |= code_version() | {"finished": datetime.now(UTC).isoformat(timespec="seconds")}
    print(json.dumps(record))
    if ledger_path:
        print(json.dumps(append_chunk(Path(ledger_path), record)["totals"]))
    assert not record["failures"], record["failures"]
