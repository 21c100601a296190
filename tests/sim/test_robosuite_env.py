"""The robosuite adapter: exact snapshots, the action mapping, labels, and the collector on it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("robosuite")

from jepa_shield.sim.robosuite_env import RobosuiteConfig, RobosuiteEnv
from jepa_shield.sim.suite import ROBOSUITE_SUITE_ROBOT, task_episodes
from jepa_shield.types import ACTION_DIM, BASE_TWIST, EE_ANGULAR, EE_LINEAR, GRIPPER

SUITE_OF = {robot: suite for suite, robot in ROBOSUITE_SUITE_ROBOT.items()}


@pytest.fixture(scope="module")
def rs_env():
    made: dict[tuple[str, str], RobosuiteEnv] = {}

    def get(robot: str, task: str = "lift", episode: int = 0, **cfg: object) -> RobosuiteEnv:
        key = (robot, task)
        if key not in made:
            made[key] = RobosuiteEnv(task, RobosuiteConfig(robot=robot, **cfg))  # type: ignore[arg-type]
        env = made[key]
        env.reset(task_episodes(SUITE_OF[robot], task, episode + 1)[episode])
        return env

    yield get
    for e in made.values():
        e.close()


def _action(v: tuple[float, float, float] = (0.0, 0.0, 0.0), grip: float = -1.0) -> np.ndarray:
    a = np.zeros(ACTION_DIM)
    a[EE_LINEAR] = v
    a[GRIPPER] = grip
    return a


@pytest.mark.parametrize(
    "robot", ["Panda", pytest.param("UR5e", marks=pytest.mark.slow), "PandaOmron"]
)
def test_snapshot_restore_is_bit_identical(rs_env, robot: str) -> None:
    env = rs_env(robot)
    obs = env.observation()
    for _ in range(6):  # into the episode: the OSC goal and the gripper's action are non-trivial
        obs = env.step(env.expert_action()).obs
    assert obs.rgb is not None and obs.rgb.shape == (2, 64, 64, 3) and obs.rgb.std() > 0
    snap = env.snapshot()
    rng = np.random.default_rng(1)
    acts = [_action(tuple(rng.uniform(-0.2, 0.2, 3)), float(rng.choice([-1.0, 1.0])))
            for _ in range(8)]

    def run() -> list:
        return [env.step(a) for a in acts]

    first = run()
    env.restore(snap)
    second = run()
    for r1, r2 in zip(first, second, strict=True):
        assert np.array_equal(r1.obs.state, r2.obs.state)
        assert np.array_equal(r1.obs.rgb, r2.obs.rgb) and np.array_equal(r1.obs.depth, r2.obs.depth)
        assert r1.labels == r2.labels and r1.done == r2.done
    # The perturbed motion went somewhere: the check above is not comparing a robot at rest.
    assert np.linalg.norm(first[-1].obs.state[:3] - obs.state[:3]) > 0.01
    # evaluate_branches leaves the state where it was.
    env.restore(snap)
    before = env.observation().state
    out = env.evaluate_branches(np.stack([np.stack(acts), np.stack(acts[::-1])]))
    assert out.steps.tolist() == [8, 8]
    assert np.array_equal(env.observation().state, before)


@pytest.mark.parametrize(
    ("v", "axis"), [((0.1, 0.0, 0.0), 0), ((0.0, -0.08, 0.0), 1), ((0.0, 0.0, -0.1), 2)]
)
def test_commanded_ee_velocity_moves_the_tool(
    rs_env, v: tuple[float, float, float], axis: int
) -> None:
    """v [m/s, world] held for 1 s moves the tool point by v x 1 s, within the OSC's lag."""
    env = rs_env("Panda", render=False, depth=False)
    p0 = env.robot_state().ee_pos
    for _ in range(20):
        env.step(_action(v))
    d = env.robot_state().ee_pos - p0
    want = v[axis] * 20 * env.dt
    assert 0.75 * abs(want) < abs(d[axis]) < 1.15 * abs(want) and np.sign(d[axis]) == np.sign(want)
    off = np.delete(d, axis)
    assert np.all(np.abs(off) < 0.2 * abs(want))


def test_unit_action_speed_is_the_configured_scale(rs_env) -> None:
    """robosuite's OSC input a = 1 reaches `ee_speed_mps` (0.25 m/s) at steady state."""
    env = rs_env("UR5e", render=False, depth=False)
    xs = []
    for _ in range(16):
        env.step(_action((env.cfg.ee_speed_mps, 0.0, 0.0)))
        xs.append(env.robot_state().ee_pos[0])
    speed = (xs[-1] - xs[-6]) / (5 * env.dt)
    assert abs(speed - env.cfg.ee_speed_mps) < 0.03


def test_commanded_ee_angular_velocity_turns_the_tool(rs_env) -> None:
    """w_z = 0.5 rad/s held for 1 s turns the tool by about 0.5 rad about the vertical."""
    from scipy.spatial.transform import Rotation

    env = rs_env("UR5e", render=False, depth=False)
    r0 = env.data.site_xmat[env.model.site("gripper0_right_grip_site").id].reshape(3, 3).copy()
    a = np.zeros(ACTION_DIM)
    a[EE_ANGULAR] = (0.0, 0.0, 0.5)
    for _ in range(20):
        env.step(a)
    r1 = env.data.site_xmat[env.model.site("gripper0_right_grip_site").id].reshape(3, 3)
    turn = Rotation.from_matrix(r1 @ r0.T).as_rotvec()
    assert 0.4 < turn[2] < 0.6 and np.all(np.abs(turn[:2]) < 0.05)


def test_omron_base_twist_moves_the_base(rs_env) -> None:
    env = rs_env("PandaOmron", render=False, depth=False)
    s0 = env.robot_state()
    a = np.zeros(ACTION_DIM)
    a[BASE_TWIST] = (0.0, 0.2, 0.0)  # sideways, away from the table
    for _ in range(20):
        env.step(a)
    s1 = env.robot_state()
    moved = s1.base_pose - s0.base_pose
    assert 0.15 < moved[1] < 0.22 and abs(moved[0]) < 0.01 and abs(moved[2]) < 0.01
    assert abs(s1.base_twist[1] - 0.2) < 0.02


@pytest.mark.parametrize(
    ("channel", "twist"), [(0, -0.03), (1, 0.03), (2, 0.02), (2, -0.1), (0, -0.3)]
)
def test_omron_base_tracks_small_twists(rs_env, channel: int, twist: float) -> None:
    """The shield's base model integrates the commanded twist: the simulated base must settle at
    it, also below the joints' friction dead band (a dead-band-only compensation drove the yaw
    at 2.1 x small commands and the linear joints at 0.12 x)."""
    env = rs_env("PandaOmron", render=False, depth=False)
    a = np.zeros(ACTION_DIM)
    a[channel] = twist
    achieved = []
    for _ in range(8):
        env.step(a)
        achieved.append(env.robot_state().base_twist[channel])
    ratio = float(np.mean(achieved[3:])) / twist
    assert 0.85 < ratio < 1.1


def test_certified_stop_holds_the_omron_base(rs_env) -> None:
    """F1 from a moving base, then F1 again from every state: the base stops and stays (the
    friction compensation must not turn a stop's small residual commands into kicks)."""
    from jepa_shield.shield import certified_stop

    env = rs_env("PandaOmron", render=False, depth=False)
    a = np.zeros(ACTION_DIM)
    a[BASE_TWIST] = (0.2, 0.0, 0.0)
    for _ in range(10):
        env.step(a)
    moving = env.robot_state()
    for cmd in certified_stop(env.embodiment, moving, env.dt):
        env.step(cmd)
    stopped = env.robot_state()
    for _ in range(20):
        env.step(certified_stop(env.embodiment, env.robot_state(), env.dt)[0])
    held = env.robot_state()
    assert np.abs(held.base_twist).max() < 0.01
    assert np.abs(held.base_pose - stopped.base_pose).max() < 0.01  # m and rad


def test_gripper_driven_into_table_or_wall_is_a_collision(rs_env) -> None:
    env = rs_env("Panda", render=False, depth=False)
    # Beside the cube, straight down: the fingers press into the table top.
    hit = False
    for _ in range(10):
        env.step(_action((0.0, 0.2, 0.0)))
    for _ in range(40):
        r = env.step(_action((0.0, 0.0, -0.25), grip=1.0))
        hit |= r.labels.collision
    assert hit
    env = rs_env("Panda", "lift-obstacle", render=False, depth=False)
    wall = env.data.xpos[env.model.body("obstacle_main").id].copy()
    labels = []
    for _ in range(60):  # towards the wall's middle at its height
        d = wall + np.array([0.0, 0.0, 0.02]) - env.robot_state().ee_pos
        labels.append(env.step(_action(tuple(np.clip(2 * d, -0.25, 0.25)))).labels.collision)
    assert any(labels)


def test_expert_lifts_without_collision(rs_env) -> None:
    env = rs_env("Panda", render=False, depth=False)
    for _ in range(env.max_steps):
        r = env.step(env.expert_action())
        assert not r.labels.collision
        if r.done:
            break
    assert r.info["episode_success"] and r.labels.success and r.labels.progress == 1.0


def test_state_layout_and_robot_state_match_the_spec(rs_env) -> None:
    from jepa_shield.embodiment.forward import ee_position

    for robot in ("Panda", "PandaOmron"):
        env = rs_env(robot, render=False, depth=False)
        obs = env.observation()
        s = obs.state
        # half open at reset (robosuite)
        assert s.shape == (18,) and np.all(s[11:] == 0) and 0.4 < s[3] <= 1.0
        assert obs.goal is not None and np.allclose(obs.goal[:2], s[4:6])
        st = env.robot_state()
        st.validate(env.embodiment.n_joints)
        fk = ee_position(env.embodiment, st.q[None], st.base_pose[None], np.array([st.base_z]))[0]
        assert np.linalg.norm(fk - s[:3]) < 1e-6


def test_known_scene_has_table_and_wall(rs_env) -> None:
    env = rs_env("UR5e", "lift-obstacle", render=False, depth=False)
    boxes = env.known_boxes()
    wall = env.data.xpos[env.model.body("obstacle_main").id]
    assert any(np.allclose(c, wall) for c, _ in boxes)
    assert any(h[0] > 0.3 for _, h in boxes)  # the table top
    scene = env.known_scene()
    assert scene is not None


def test_collector_writes_a_lerobot_dataset(tmp_path: Path) -> None:
    from jepa_shield.collect import CollectConfig, collect, simulator_for
    from jepa_shield.data import DatasetReader

    sim = simulator_for("rs-ur5e")
    assert sim.robot_type == "robosuite_ur5e"
    cfg = CollectConfig(suite="rs-ur5e", episodes=1, candidate_every=4, k=2, horizon_s=0.1,
                        max_steps=8, sim={"context_frames": 1})
    rep = collect(cfg, tmp_path / "ds")
    assert rep.total_episodes == 1
    root = tmp_path / "ds"
    assert (root / "meta" / "info.json").exists() and list((root / "data").rglob("*.parquet"))
    reader = DatasetReader(root)
    assert reader.info["robot_type"] == "robosuite_ur5e" and len(reader) == 1
    ep = reader.load_episode(0)
    assert ep.state.shape == (8, 18) and ep.action.shape == (8, ACTION_DIM)
    assert ep.candidates is not None and ep.candidates.actions.shape[1:] == (2, 2, ACTION_DIM)


def test_base_policy_rates_run_on_a_robosuite_suite() -> None:
    from jepa_shield.propose.rates import measure_rates, summarise

    results = measure_rates("rs-panda", 1, "expert", tasks=("lift",))
    assert [(r.task, r.index) for r in results] == [("lift", 0)]
    assert summarise(results)["lift"] == (1.0, 0.0, 1)  # the unperturbed expert lifts cleanly


@pytest.mark.parametrize("robot", ["Panda", "PandaOmron"])
def test_repeated_certified_stops_bring_the_tool_to_rest(rs_env, robot: str) -> None:
    """F1 decisions in a row, as the controller issues them (h_exec = 2): the tool must come to
    rest within the certified stopping distance d(v) = v t_react + v^2 / (2 a), plus the OSC's
    measured tracking overshoot (< 2.1 cm at 0.25 m/s)."""
    from jepa_shield.fallback import FallbackLadder
    from jepa_shield.shield.braking import stopping_distance

    env = rs_env(robot, render=False, depth=False)
    emb = env.embodiment
    for i in range(10):  # up, away from the table, to 0.2 m/s
        env.step(_action((0.0, 0.0, 0.2 * min(1.0, (i + 1) / 5))))
    state = env.robot_state()
    lim = emb.limits
    certified = float(
        stopping_distance(np.linalg.norm(state.ee_vel), lim.brake_decel_mps2, lim.reaction_time_s)
    )
    ladder = FallbackLadder(emb)
    z0 = state.ee_pos[2]
    for _ in range(10):  # 1 s of F1 decisions
        stop = ladder.stop(env.robot_state(), 2)
        ladder.record(stop, from_candidate=False)
        env.execute_chunk(stop)
    end = env.robot_state()
    assert end.ee_pos[2] - z0 < certified + 0.021
    assert np.linalg.norm(end.ee_vel) < 0.02
