"""The control step's logic (Algorithm 1) with test-double shields and scorers.

The shield dominance property against the real shield lives in tests/test_dominance.py.
"""

import time

import numpy as np
import pytest

from jepa_shield.controller import Controller, ControllerConfig, GateConfig
from jepa_shield.embodiment import parse_embodiment
from jepa_shield.fallback import FallbackConfig, detour_fan
from jepa_shield.types import (
    ACTION_DIM,
    N_CHECKS,
    ActionChunks,
    Observation,
    RiskEstimate,
    RobotState,
    Rung,
    ScorerUnavailable,
    ShieldVerdict,
)

TOY_ARM = {
    "name": "toy_arm",
    "kind": "arm",
    "control": "ee_twist",
    "live_channels": ["ee_vx", "ee_vy", "ee_vz", "gripper"],
    "dt": 0.05,
    "limits": {"ee_lin_vel": 1.0, "brake_decel_mps2": 2.0, "reaction_time_s": 0.05},
}
EMB = parse_embodiment(TOY_ARM)
K, H = 4, 6


def state(ee_vel=(0.0, 0.0, 0.0)) -> RobotState:
    z = np.zeros(0)
    return RobotState(0.0, z, z, np.zeros(3), np.zeros(3), np.zeros(3), np.array(ee_vel))


OBS = Observation(state=np.zeros(4))


class LimitShield:
    """Admits a chunk iff every command stays within +-limit (a stand-in for C_emb)."""

    def __init__(self, limit: float = 0.5) -> None:
        self.limit = limit
        self.calls = 0

    def check(self, state, cand, scene, h_exec, now=None):
        self.calls += 1
        ok = np.all(np.abs(cand.actions) <= self.limit, axis=(1, 2))
        passed = np.repeat(ok[:, None], N_CHECKS, axis=1)
        reasons = tuple(() if o else ("c3_vel_acc",) for o in ok)
        return ShieldVerdict(passed, np.where(passed, 1.0, -1.0), np.ones(N_CHECKS, bool), reasons)


class FixedProposer:
    def __init__(self, actions: np.ndarray) -> None:
        self.actions = actions
        self.calls = 0

    def propose(self, obs, emb, k, rng):
        self.calls += 1
        return ActionChunks(self.actions.copy(), emb.dt, emb.mask)


def candidates(speeds) -> np.ndarray:
    a = np.zeros((len(speeds), H, ACTION_DIM))
    a[:, :, 3] = np.asarray(speeds)[:, None]
    return a


def risk(p_coll, u=None) -> RiskEstimate:
    p = np.asarray(p_coll, dtype=float)
    z = np.zeros_like(p)
    return RiskEstimate(z, p, z, z, z if u is None else np.asarray(u, float))


class TableScorer:
    def __init__(self, est):
        self.est = est

    def score(self, obs, cand, emb):
        return self.est


def make(speeds, scorer=None, shield=None, **cfg) -> Controller:
    config = ControllerConfig(k=len(speeds), h_exec=2, **cfg)
    return Controller(
        EMB, FixedProposer(candidates(speeds)), scorer, shield or LimitShield(), config
    )


def test_picks_lowest_cost_admissible_candidate():
    ctl = make([0.1, 0.2, 0.3, 0.4], TableScorer(risk([0.9, 0.8, 0.1, 0.5])))
    d = ctl.step(OBS, state(), scene=None)
    assert d.rung == Rung.CANDIDATE and d.chosen == 2 and d.intervened
    np.testing.assert_array_equal(d.executed, candidates([0.3])[0, :2])


def test_scorer_cannot_admit_a_rejected_candidate():
    # Candidate 3 breaks the limit; the scorer loves it.
    ctl = make([0.1, 0.2, 0.3, 0.9], TableScorer(risk([0.9, 0.9, 0.9, 0.0])))
    d = ctl.step(OBS, state(), scene=None)
    assert d.chosen != 3 and d.admissible[d.chosen]


@pytest.mark.parametrize(
    ("scorer_risk", "status"),
    [
        (risk([np.nan, 0.1, 0.1, 0.1]), "invalid"),
        (risk([np.inf, 0.1, 0.1, 0.1]), "invalid"),
        (risk([1.5, 0.1, 0.1, 0.1]), "invalid"),
        (risk([0.1, 0.1]), "invalid"),
        ("not a risk estimate", "invalid"),
    ],
)
def test_bad_scorer_output_degrades_to_proposer_plus_shield(scorer_risk, status):
    ctl = make([0.9, 0.2, 0.3, 0.4], TableScorer(scorer_risk))
    d = ctl.step(OBS, state(), scene=None)
    assert d.scorer_status == status and d.chosen == 1 and not d.intervened
    assert ctl.counts[f"scorer_{status}"] == 1


class RaisingScorer:
    def score(self, obs, cand, emb):
        raise RuntimeError("model exploded")


class StaleScorer:
    def score(self, obs, cand, emb):
        raise ScorerUnavailable("ranking too old", status="stale")


class SleepingScorer:
    def __init__(self, s):
        self.s = s

    def score(self, obs, cand, emb):
        time.sleep(self.s)
        return risk([0.0, 0.0, 0.0, 1.0])


def test_raising_and_stale_scorers_are_counted():
    ctl = make([0.1, 0.2, 0.3, 0.4], RaisingScorer())
    assert ctl.step(OBS, state(), None).scorer_status == "error"
    ctl = make([0.1, 0.2, 0.3, 0.4], StaleScorer())
    d = ctl.step(OBS, state(), None)
    assert d.scorer_status == "stale" and d.chosen == 0 and ctl.counts["scorer_stale"] == 1


def test_hung_scorer_never_blocks_the_tick():
    ctl = make([0.1, 0.2, 0.3, 0.4], SleepingScorer(0.5), scorer_timeout_s=0.02)
    t0 = time.perf_counter()
    first = ctl.step(OBS, state(), None)
    second = ctl.step(OBS, state(), None)  # the first call is still running: skipped, not queued
    elapsed = time.perf_counter() - t0
    assert first.scorer_status == "timeout" and second.scorer_status == "busy"
    assert elapsed < 0.2 and first.chosen == 0


def test_conformal_rule_only_removes_candidates():
    ctl = make(
        [0.1, 0.2, 0.3, 0.9], TableScorer(risk([0.6, 0.1, 0.7, 0.0])), conformal_threshold=0.5
    )
    d = ctl.step(OBS, state(), None)
    np.testing.assert_array_equal(d.admissible, [False, True, False, False])
    assert d.chosen == 1 and "conformal_p_coll" in d.reasons[0]


@pytest.mark.parametrize("on_empty", ["ladder", "stop"])
def test_an_empty_set_runs_the_ladder_unless_the_configuration_stops(on_empty):
    """Unshielded baselines: a pass-through shield admits everything, the conformal rule empties
    the set, and `on_empty="stop"` executes the certified stop without consulting the ladder
    (whose manoeuvres the pass-through could not check)."""
    from jepa_shield.eval.baselines import PassThroughShield

    shield = PassThroughShield()
    ctl = make([0.1, 0.2, 0.3, 0.4], TableScorer(risk([0.6] * 4)), shield=shield,
               conformal_threshold=0.5, on_empty=on_empty)
    ladder, act = [], ctl.fallback.act

    def asked(ctx):
        ladder.append(ctx)
        return act(ctx)

    ctl.fallback.act = asked
    d = ctl.step(OBS, state(ee_vel=(0.4, 0.0, 0.0)), None)
    assert not d.admissible.any() and ctl.counts["rejected"] == 4
    if on_empty == "stop":
        assert d.rung == Rung.F1_STOP and not ladder
        np.testing.assert_array_equal(
            d.executed, ctl.fallback.stop(state(ee_vel=(0.4, 0.0, 0.0)), 2)
        )
        assert np.any(d.executed != 0)  # a deceleration from 0.4 m/s, not a zero command
    else:
        assert len(ladder) == 1


def test_the_pass_through_shield_admits_every_candidate_and_applies_no_check():
    from jepa_shield.eval.baselines import PassThroughShield

    cand = ActionChunks(candidates([0.1, 5.0]), EMB.dt, EMB.mask)
    v = PassThroughShield().check(state(), cand, None, 2)
    assert v.admissible.all() and not v.applicable.any() and v.reasons == ((), ())
    d = make([0.1, 5.0], shield=PassThroughShield()).step(OBS, state(), None)
    assert d.rung == Rung.CANDIDATE and d.chosen == 0  # the proposer's first: B1


def test_gate_leaves_confident_clear_decisions_to_the_proposer():
    est = risk([0.5, 0.0, 0.9, 0.9], u=[0.0, 0.0, 0.0, 0.0])
    gate = GateConfig(enabled=True, u_threshold=0.1, margin=0.01)
    d = make([0.1, 0.2, 0.3, 0.4], TableScorer(est), gate=gate).step(OBS, state(), None)
    assert d.chosen == 0 and not d.intervened
    uncertain = risk([0.5, 0.0, 0.9, 0.9], u=[0.0, 0.5, 0.0, 0.0])
    d = make([0.1, 0.2, 0.3, 0.4], TableScorer(uncertain), gate=gate).step(OBS, state(), None)
    assert d.chosen == 1 and d.intervened


def test_random_selection_stays_admissible():
    ctl = make([0.9, 0.2, 0.9, 0.4], selection="random")
    for _ in range(20):
        d = ctl.step(OBS, state(), None)
        assert d.chosen in (1, 3)


def test_empty_set_while_moving_brakes_with_the_certified_stop():
    ctl = make([0.9, 0.9, 0.9, 0.9])
    d = ctl.step(OBS, state(ee_vel=(0.3, 0.0, 0.0)), None)
    assert d.rung == Rung.F1_STOP and d.chosen is None
    assert d.executed.shape == (2, ACTION_DIM) and 0 <= d.executed[0, 3] <= 0.3


def test_ladder_recovers_by_reverse_replay_when_at_rest():
    prop = FixedProposer(candidates([0.2, 0.2, 0.2, 0.2]))
    ctl = Controller(EMB, prop, None, LimitShield(), ControllerConfig(k=4, h_exec=2))
    ctl.step(OBS, state(), None)  # executes +0.2 for two steps
    prop.actions = candidates([0.9, 0.9, 0.9, 0.9])  # the world got worse: nothing admissible
    d = ctl.step(OBS, state(), None)
    assert d.rung == Rung.F2_RECOVER
    np.testing.assert_allclose(d.executed[:, 3], [-0.2, -0.2])


def test_ladder_replans_then_escalates():
    class Widening(FixedProposer):
        def __init__(self, actions, wide):
            super().__init__(actions)
            self.wide = wide

        def widened(self, tau_scale):
            return FixedProposer(self.wide)

    wide = candidates([0.9] * 7 + [0.1])
    ctl = Controller(
        EMB,
        Widening(candidates([0.9] * 4), wide),
        None,
        LimitShield(),
        ControllerConfig(k=4, h_exec=2),
    )
    d = ctl.step(OBS, state(), None)
    assert d.rung == Rung.F3_REPLAN and d.executed[0, 3] == pytest.approx(0.1)

    calls = []
    config = ControllerConfig(k=4, h_exec=2, fallback=FallbackConfig())
    # LimitShield(0.2) also rejects F3's detour fan (side-steps at 0.25 x the 1 m/s limit).
    ctl = Controller(
        EMB,
        FixedProposer(candidates([0.9] * 4)),
        None,
        LimitShield(0.2),
        config,
        escalate=calls.append,
    )
    d = ctl.step(OBS, state(), None)
    assert d.rung == Rung.F4_ESCALATE and len(calls) == 1 and len(calls[0]) == 1
    np.testing.assert_array_equal(d.executed, 0.0)
    assert ctl.fallback.counts["F4_ESCALATE"] == 1


def test_failing_proposer_falls_back():
    class Broken:
        def propose(self, obs, emb, k, rng):
            raise RuntimeError("policy server down")

    ctl = Controller(EMB, Broken(), None, LimitShield(), ControllerConfig(k=4))
    d = ctl.step(OBS, state(ee_vel=(0.2, 0, 0)), None)
    assert d.rung == Rung.F1_STOP and ctl.counts["proposer_error"] == 1


def test_malformed_candidates_from_proposer_fall_back():
    ctl = Controller(
        EMB, FixedProposer(np.zeros((4, 6, 3))), None, LimitShield(), ControllerConfig(k=4)
    )
    assert ctl.step(OBS, state(), None).rung != Rung.CANDIDATE


def test_raising_shield_admits_nothing():
    class Exploding:
        def check(self, *a, **k):
            raise RuntimeError("bug")

    ctl = make([0.1, 0.2, 0.3, 0.4], shield=Exploding())
    d = ctl.step(OBS, state(), None)
    assert d.rung != Rung.CANDIDATE and ctl.counts["shield_error"] >= 1


def test_decision_log_records_each_step():
    ctl = make([0.1, 0.2, 0.3, 0.4], TableScorer(risk([0.1, 0.2, 0.3, 0.4])))
    for _ in range(3):
        ctl.step(OBS, state(), None)
    assert len(ctl.log) == 3 and ctl.log[-1].risk is not None and ctl.counts["CANDIDATE"] == 3


def test_scorer_without_deadline_runs_inline_in_the_callers_thread():
    import threading

    seen = []

    class Recording:
        def score(self, obs, cand, emb):
            seen.append(threading.current_thread())
            return risk([0.9, 0.1, 0.9, 0.9])

    ctl = make([0.1, 0.2, 0.3, 0.4], Recording(), scorer_timeout_s=None)
    d = ctl.step(OBS, state(), None)
    assert d.chosen == 1 and seen == [threading.current_thread()]


def test_a_late_scorer_cannot_edit_what_the_shield_checked():
    """A scorer that outlives its deadline and then rewrites the candidates in place."""

    class Tampering:
        def score(self, obs, cand, emb):
            time.sleep(0.05)
            cand.actions[:] = 5.0  # far outside the shield's limit
            return risk([0.0, 0.0, 0.0, 0.0])

    ctl = make([0.1, 0.2, 0.3, 0.4], Tampering(), scorer_timeout_s=0.01)
    d = ctl.step(OBS, state(), None)
    time.sleep(0.1)  # the scorer has now finished its edit
    assert d.scorer_status == "timeout"
    np.testing.assert_array_equal(d.executed, candidates([0.1])[0, :2])
    np.testing.assert_array_equal(ctl.log[-1].candidates.actions, candidates([0.1, 0.2, 0.3, 0.4]))


def test_f3_detours_around_the_failed_nominal_towards_its_end_point():
    """No `widened` proposer: F3 side-steps (the fan), and of the admissible detours picks the
    one ending nearest the nominal chunk's end point."""
    ctl = make([0.9, 0.9, 0.9, 0.9])  # LimitShield(0.5): every candidate rejected
    d = ctl.step(OBS, state(), None)
    assert d.rung == Rung.F3_REPLAN
    np.testing.assert_allclose(d.executed[:, 3], [0.25, 0.25])  # the +x side-step: towards +x
    assert (
        ctl.fallback.counts["F3_REPLAN_tried"] == 1
        and ctl.fallback.success_rates()["F3_REPLAN"] == 1.0
    )


def test_detour_fan_spans_the_live_channels_within_limits():
    nominal = candidates([0.9])[0]
    nominal[:, 9] = 0.7
    fan = detour_fan(nominal, EMB, 64, 0.25)
    assert fan.shape == (36, H, ACTION_DIM)  # 6 axis + 12 diagonal directions, 2 families each
    np.testing.assert_array_equal(fan[..., 9], 0.7)  # the gripper keeps its command
    assert np.all(fan[..., ~EMB.mask] == 0.0)
    assert np.all(np.linalg.norm(fan[..., 3:6], axis=-1) <= 1.0 + 1e-12)
    side = fan[0::2, 0, 3:6]  # first step of every side-step: every direction, both signs
    assert {tuple(np.sign(v).astype(int)) for v in side} >= {
        (1, 0, 0),
        (-1, 0, 0),
        (0, 0, 1),
        (0, 0, -1),
    }
    np.testing.assert_array_equal(fan, detour_fan(nominal, EMB, 64, 0.25))  # deterministic


def test_f1_ends_when_the_tool_is_at_rest_whatever_the_joints_do():
    arm = parse_embodiment({**TOY_ARM, "name": "toy_arm_rest"})
    ctl = Controller(
        arm,
        FixedProposer(candidates([0.2] * 4)),
        None,
        LimitShield(),
        ControllerConfig(k=4, h_exec=2),
    )
    ctl.step(OBS, state(), None)  # executes +0.2
    ctl.proposer.actions = candidates([0.9] * 4)
    slow = state(ee_vel=(0.05, 0.0, 0.0))  # below the rest speed (2 m/s^2 x 0.05 s = 0.1 m/s)
    d = ctl.step(OBS, slow, None)
    assert d.rung == Rung.F2_RECOVER


def test_f1_is_capped_then_the_ladder_moves_again():
    ctl = make([0.9, 0.9, 0.9, 0.9], fallback=FallbackConfig(stop_cap=3))
    moving = state(ee_vel=(0.3, 0.0, 0.0))
    rungs = [ctl.step(OBS, moving, None).rung for _ in range(5)]
    assert rungs == [Rung.F1_STOP] * 3 + [Rung.F3_REPLAN, Rung.F1_STOP]


def test_f2_replays_only_admitted_motion():
    prop = FixedProposer(candidates([0.2, 0.2, 0.2, 0.2]))
    ctl = Controller(EMB, prop, None, LimitShield(), ControllerConfig(k=4, h_exec=2))
    ctl.step(OBS, state(), None)  # admitted: +0.2 for two steps
    prop.actions = candidates([0.9] * 4)
    # a stop: not recorded
    assert ctl.step(OBS, state(ee_vel=(0.3, 0.0, 0.0)), None).rung == Rung.F1_STOP
    d = ctl.step(OBS, state(), None)
    assert d.rung == Rung.F2_RECOVER
    np.testing.assert_allclose(d.executed[:, 3], [-0.2, -0.2])  # the candidate's motion reversed


def test_the_proposer_and_f3_see_the_shields_scene_in_their_context():
    """Clearance-aware proposers read the shield's scene from the observation's context, at the
    control step and in F3's replan; the caller's observation is left as it was."""
    seen = []

    class Looking(FixedProposer):
        def propose(self, obs, emb, k, rng):
            seen.append(obs.extras.get("scene"))
            return super().propose(obs, emb, k, rng)

        def widened(self, tau_scale):
            return self

    class Scene:
        def clearance(self, x):
            return np.ones(len(x))

    scene = Scene()
    ctl = Controller(
        EMB, Looking(candidates([0.9] * 4)), None, LimitShield(), ControllerConfig(k=4, h_exec=2)
    )
    ctl.step(OBS, state(), scene)
    assert seen == [scene, scene] and "scene" not in OBS.extras
    ctl.step(OBS, state(), None)
    assert seen[2] is None
