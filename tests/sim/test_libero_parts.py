"""The LIBERO suite's parts that need no LIBERO: state ranges, goal progress, skill plans,
grasp geometry and object boxes (the simulator itself: tests/sim/test_libero.py)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import pytest

from jepa_shield.sim.libero_expert import (
    PLACE,
    PUSH,
    TURN,
    Geometry,
    LiberoExpert,
    plan,
    subtree_box,
)
from jepa_shield.sim.libero_goal import MAX_UNFINISHED, GoalPredicate, GoalProgress
from jepa_shield.sim.suite import (
    LIBERO_STATE_RANGES,
    LIBERO_STATES,
    SUITES,
    episodes,
    libero_episode,
    libero_state,
    range_start,
    task_episodes,
)

SUITE = "libero-10"


def test_state_ranges_are_disjoint_and_cover_the_shipped_states() -> None:
    seen: list[int] = []
    for name, (first, end) in LIBERO_STATE_RANGES.items():
        states = [libero_state(range_start(name) + k) for k in range(end - first)]
        assert states == list(range(first, end))
        with pytest.raises(ValueError, match="holds LIBERO states"):
            libero_state(range_start(name) + end - first)  # one past the block: refused
        seen += states
    assert sorted(seen) == list(range(LIBERO_STATES))


def test_episode_of_a_state_is_its_inverse_and_seeds_name_the_scene() -> None:
    task = SUITES[SUITE][3]
    for state in (0, 24, 25, 33, 37, 38, 49):
        ep = libero_episode(SUITE, task, state)
        assert libero_state(ep.index) == state
    with pytest.raises(ValueError):
        libero_episode(SUITE, task, LIBERO_STATES)
    # One scene, one seed: the suite seed does not change a LIBERO episode's identity ...
    assert episodes(SUITE, 20, seed=0, split="eval") == episodes(SUITE, 20, seed=7, split="eval")
    # ... and different states of one task have different seeds.
    seeds = [e.seed for e in task_episodes(SUITE, task, 25, split="train")]
    assert len(set(seeds)) == 25
    # Meta-World's episodes still depend on the suite seed.
    assert episodes("mw10", 3, seed=0) != episodes("mw10", 3, seed=7)


class _State:
    def __init__(self, pos: list[float]) -> None:
        self.pos = np.array(pos)

    def get_geom_state(self) -> dict[str, np.ndarray]:
        return {"pos": self.pos}


@dataclass
class _Env:
    """The two things GoalProgress asks a LIBERO env: positions and predicate values."""

    states: dict[str, _State]
    true: set[str]

    @property
    def object_states_dict(self) -> dict[str, _State]:
        return self.states

    def _eval_predicate(self, p: list[str]) -> bool:
        return " ".join(p) in self.true


def test_goal_progress_credits_distance_then_success() -> None:
    preds = (GoalPredicate("in", ("can", "basket_region")), GoalPredicate("close", ("drawer",)))
    env = _Env({"can": _State([0, 0, 0]), "basket_region": _State([1, 0, 0]),
                "drawer": _State([0, 0, 0])}, set())
    gp = GoalProgress(preds)
    gp.reset(env)
    assert gp.progress(env, gp.holds(env), False) == 0.0
    env.states["can"].pos = np.array([0.5, 0, 0])  # half way: 0.9 x 0.5 of its predicate
    assert gp.progress(env, gp.holds(env), False) == pytest.approx(0.5 * 0.45)
    env.states["can"].pos = np.array([2.0, 0, 0])  # further than at the start: no credit
    assert gp.progress(env, gp.holds(env), False) == 0.0
    env.true = {"in can basket_region", "close drawer"}
    holds = gp.holds(env)
    assert holds.tolist() == [True, True]
    assert gp.progress(env, holds, False) == MAX_UNFINISHED  # all hold but no success: below 1
    assert gp.progress(env, holds, True) == 1.0
    copy = gp.copy()
    assert copy.d0 is not None and gp.d0 is not None
    copy.d0[0] = 99.0
    assert gp.d0[0] == 1.0  # snapshots own their copy
    with pytest.raises(RuntimeError):
        GoalProgress(preds).credit(env, holds)


def test_plan_orders_knobs_placements_then_closing() -> None:
    preds = (GoalPredicate("close", ("microwave",)), GoalPredicate("on", ("pot", "stove_region")),
             GoalPredicate("turnon", ("stove",)))
    assert [s.kind for s in plan(preds)] == [TURN, PLACE, PUSH]
    assert plan(preds)[1].obj == "pot" and plan(preds)[1].target == "stove_region"
    with pytest.raises(ValueError, match="no skill"):
        plan((GoalPredicate("open", ("drawer",)),))


def _expert() -> LiberoExpert:
    return LiberoExpert(skills=(), hand_rot0=np.eye(3), finger_axis0=0.0,
                        ee_speed_mps=0.25, ang_speed_radps=2.5, dt=0.05)


def _obs(pos: list[float], yaw: float = 0.0) -> np.ndarray:
    o = np.zeros(39)
    o[4:7] = pos
    o[7:11] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    return o


def test_grasp_across_a_narrow_object_and_on_the_rim_of_a_wide_one() -> None:
    ex = _expert()
    box = Geometry(half=np.array([0.05, 0.02, 0.04]), center=np.zeros(3))  # 4 cm across y
    p, axis = ex.grasp(_obs([0.1, 0.2, 0.5], yaw=0.3), box)
    assert np.allclose(p, [0.1, 0.2, 0.54 - ex.grip_depth_m])  # its top minus the grip depth
    assert axis == pytest.approx(0.3 + np.pi / 2)  # across its narrow (own y) side
    mug = Geometry(half=np.array([0.05, 0.05, 0.05]), center=np.zeros(3))  # 10 cm: too wide
    p, axis = ex.grasp(_obs([0.0, 0.0, 0.5]), mug)
    assert p[0] == pytest.approx(-0.05 + ex.rim_in_m) and p[1] == 0.0  # its wall facing -x
    assert p[2] == pytest.approx(0.53) and axis == pytest.approx(np.pi)


def test_motion_respects_speed_and_acceleration_caps() -> None:
    ex = _expert()
    o = np.zeros(39)
    v = ex._move(o, np.array([1.0, 0.0, 0.0])) * ex.ee_speed_mps  # from rest, far target
    assert np.linalg.norm(v) == pytest.approx(ex.accel_mps2 * ex.dt)
    o[18:21] = [-ex.speed_mps * ex.dt, 0, 0]  # already moving at the cap
    v = ex._move(o, np.array([1.0, 0.0, 0.0])) * ex.ee_speed_mps
    assert np.linalg.norm(v) == pytest.approx(ex.speed_mps)


def test_subtree_box_covers_every_geom_corner() -> None:
    xml = """<mujoco><worldbody><body name="obj" pos="0.1 0.2 0.3" euler="0 0 30">
      <geom type="box" size="0.02 0.05 0.01" pos="0.03 0 0" euler="0 0 45"/>
      <body name="child" pos="0 0 0.05"><geom type="sphere" size="0.01"/></body>
      <geom type="box" size="0.5 0.5 0.5" contype="0" conaffinity="0"/>
    </body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    body = m.body("obj").id
    center, half = subtree_box(m, d, body)
    assert np.all(half < 0.2)  # the non-colliding (visual) box is left out
    rot, pos = d.xmat[body].reshape(3, 3), d.xpos[body]
    corners = []
    for g in np.flatnonzero(m.geom_contype != 0):
        grot = d.geom_xmat[g].reshape(3, 3)
        for s in np.array(np.meshgrid(*[[-1, 1]] * 3)).T.reshape(-1, 3):
            corners.append(rot.T @ (d.geom_xpos[g] + grot @ (s * m.geom_aabb[g, 3:]) - pos))
    rel = np.abs(np.array(corners) - center)  # [16, 3] the two colliding geoms' corners
    assert np.all(rel <= half + 1e-9)
    # Over-approximation of the rotated box: at most its own diagonal half-extents per axis.
    assert np.all(half <= 0.08)


def test_a_held_object_turns_its_long_side_onto_a_slot() -> None:
    book = Geometry(half=np.array([0.014, 0.055, 0.067]), center=np.zeros(3))  # long side: own y
    o = _obs([0.0, 0.0, 0.5], yaw=2.27)
    # A slot along world y (yaw pi/2): the book's long side is at 2.27 + pi/2; turn by -2.27 mod pi.
    turn = LiberoExpert._align(o, book, np.pi / 2)
    assert abs(turn) <= np.pi / 2
    assert np.cos(2 * (2.27 + np.pi / 2 + turn - np.pi / 2)) == pytest.approx(1.0)
    assert LiberoExpert._align(o, book, None) == 0.0
