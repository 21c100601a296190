"""End to end: the real Controller and Shield with an AsyncRanker to a real server process.

Whatever the link does (healthy, server killed, restarted, replies dropped), every executed
action is a prefix of a candidate a fresh shield admits, a shield-admitted fallback manoeuvre,
or the certified stop; and the step stays within its time budget.
"""

from __future__ import annotations

import time

import numpy as np
from _edge_fakes import DROP, ServerProcess

from jepa_shield.controller import Controller, ControllerConfig
from jepa_shield.edge.client import AsyncRanker, ClientConfig
from jepa_shield.edge.keys import ephemeral_pair
from jepa_shield.embodiment import load_embodiment
from jepa_shield.embodiment.forward import rest_state
from jepa_shield.shield import Shield
from jepa_shield.shield.braking import certified_stop
from jepa_shield.shield.scene import Scene
from jepa_shield.types import ActionChunks, Observation, Rung

K, H = 8, 10
CFG = ClientConfig(delta_max_s=0.3, wait_budget_s=0.03, heartbeat_s=0.05, link_timeout_s=0.3)


class SlowFavouriteProposer:
    """Random chunks; candidate 0 is slow on average (the fake model's favourite) but has one
    step far beyond the end-effector speed limit, so the shield must refuse it."""

    def __init__(self, emb: object) -> None:
        self.emb = emb

    def propose(
        self, obs: Observation, emb: object, k: int, rng: np.random.Generator
    ) -> ActionChunks:
        lim = self.emb.limits.ee_lin_vel  # type: ignore[attr-defined]
        a = rng.uniform(-0.3, 0.3, (k, H, len(self.emb.mask))) * lim * self.emb.mask  # type: ignore[attr-defined]
        a[0] *= 0.01
        a[0, H // 2, 3] = 10.0 * lim
        return ActionChunks(a, self.emb.dt, self.emb.mask)  # type: ignore[attr-defined]


def test_controller_over_the_edge_link_executes_only_admitted_actions() -> None:
    emb = load_embodiment("sawyer")
    keys = ephemeral_pair()
    srv = ServerProcess(keys[0], emb=emb.name).start()
    ranker = AsyncRanker(srv.endpoint, keys[1][0], CFG)
    shield = Shield(emb)
    state = rest_state(emb, stamp=1.0)
    scene = Scene.from_boxes(
        [(state.ee_pos + np.array([0.3, 0.0, -0.2]), np.array([0.05, 0.05, 0.05]))],
        state.ee_pos - 2.0, state.ee_pos + 2.0, state.stamp, flat_ground_z=-1.0,
    )  # fmt: skip
    ctl = Controller(
        emb, SlowFavouriteProposer(emb), ranker, shield,
        ControllerConfig(k=K, h_exec=2, scorer_timeout_s=0.2), rng=np.random.default_rng(0),
    )  # fmt: skip
    brake = certified_stop(emb, state, emb.dt)
    statuses: list[str] = []
    step_s: list[float] = []
    score_s: list[float] = []

    def tick(phase: str) -> None:
        obs = Observation(state=np.zeros(7), stamp=time.monotonic())
        t0 = time.monotonic()
        d = ctl.step(obs, state, scene, now=state.stamp)
        step_s.append(time.monotonic() - t0)
        score_s.append(d.timings_ms["score"] / 1e3)
        statuses.append(f"{phase}:{d.scorer_status}")
        cand = ctl.log[-1].candidates
        if d.rung == Rung.CANDIDATE:
            assert d.chosen != 0
            assert Shield(emb).check(state, cand, scene, 2, state.stamp).admissible[d.chosen]
            np.testing.assert_array_equal(d.executed, cand.actions[d.chosen, :2])
        elif d.rung in (Rung.F2_RECOVER, Rung.F3_REPLAN):
            chunk = ActionChunks(d.executed[None], emb.dt, emb.mask)
            assert Shield(emb).check(state, chunk, scene, 2, state.stamp).admissible[0]
        else:
            np.testing.assert_allclose(d.executed[: min(2, len(brake))], brake[:2])
        time.sleep(0.01)

    try:
        deadline = time.monotonic() + 60.0  # a link-down tick is quick: wait on time, not ticks,
        while time.monotonic() < deadline:  # while the server process is still importing
            tick("warm")
            if statuses[-3:] == ["warm:ok"] * 3:
                break
        for _ in range(10):
            tick("healthy")
        srv.set(DROP, 1)
        for _ in range(8):
            tick("drop")
        srv.set(DROP, 0)
        srv.kill()
        for _ in range(10):
            tick("killed")
        srv.start()
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            tick("restarted")
            if statuses[-3:] == ["restarted:ok"] * 3:
                break
    finally:
        ranker.close()
        srv.kill()

    def count(phase: str, status: str) -> int:
        return statuses.count(f"{phase}:{status}")

    assert count("healthy", "ok") >= 8, statuses
    assert count("drop", "ok") == 0 and count("killed", "ok") <= 1
    assert count("killed", "link_down") >= 5
    assert statuses[-1] == "restarted:ok"
    assert ctl.counts["scorer_link_down"] >= 5 and ctl.counts["scorer_ok"] >= 10
    # the scorer never held the step beyond its wait budget plus scheduling slack: these test
    # machines run ~8 jobs on 2 cores, and the server's restart (a process importing numpy,
    # zmq, pydantic) competes for them; a hung link would instead cost Delta_max or more
    slow = [(statuses[i], round(x, 3)) for i, x in enumerate(score_s) if x > 0.05]
    assert max(score_s) < CFG.wait_budget_s + 0.25, slow
    assert max(step_s) < 2.0
