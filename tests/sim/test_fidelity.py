"""The forward model's predicted tool path against the simulator's (sim/fidelity.py)."""

from __future__ import annotations

import numpy as np

from jepa_shield.embodiment import forward
from jepa_shield.sim.fidelity import distance_to_path, prefix_and_stop, tool_path_deviation
from jepa_shield.types import EE_LINEAR, GRIPPER


def test_distance_to_path_is_the_distance_to_the_nearest_segment() -> None:
    path = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0]])
    pts = np.array([[0.5, 0.2, 0], [1.3, 0.5, 0], [-1, 0, 0], [1, 2, 0.5], [0.5, 0, 0]])
    np.testing.assert_allclose(distance_to_path(pts, path), [0.2, 0.3, 1.0, np.hypot(1, 0.5), 0.0])
    np.testing.assert_allclose(distance_to_path(pts[:1], path[:1]), [np.hypot(0.5, 0.2)])


def _chunks(env, rng: np.random.Generator, k: int, h: int) -> np.ndarray:
    """The expert's action held, then k-1 random smooth velocity chunks around it. -> [k, H, A]"""
    a = env.expert_action()
    out = np.repeat(a[None, None], k, 0).repeat(h, 1)
    out[1:, :, EE_LINEAR] += rng.normal(0, 0.15, (k - 1, 1, 3))
    out[:, :, GRIPPER] = a[GRIPPER]
    return out


def test_meta_world_state_carries_the_mocap_target(sim_env) -> None:
    env = sim_env("push-wall")
    for _ in range(3):
        env.step(env.expert_action())
    st = env.robot_state()
    np.testing.assert_array_equal(st.ee_goal, env.data.mocap_pos[0])
    assert np.linalg.norm(st.ee_goal - st.ee_pos) > 0.005  # the hand lags its target while moving
    lead = forward.committed_lead(env.embodiment, st)
    np.testing.assert_allclose(lead, st.ee_goal - st.ee_pos, atol=1e-6)  # fixed base at yaw 0


def test_predicted_tool_path_against_the_simulator(sim_env) -> None:
    """Worst distance of the simulated hand (every Meta-World frame of a 10-step chunk and a
    6-step hold) to the predicted path, over the tracked, collision-free ones of 15 chunks from
    three moving states. Measured: 0.89 cm with the mocap target in the state, 1.52 cm without;
    the sawyer spec's 1 cm sensor margin covers the first on these chunks, not in general (over
    level 4 candidate sets it reaches 3.8 cm: docs/shield.md)."""
    env = sim_env("push-wall")
    rng = np.random.default_rng(0)
    with_goal, without = [], []
    for _ in range(3):
        for _ in range(3):
            env.step(env.expert_action())
        chunks = _chunks(env, rng, 5, 10)
        with_goal.append(tool_path_deviation(env, chunks, use_goal=True))
        without.append(tool_path_deviation(env, chunks, use_goal=False))
    assert sum(d.chunks for d in with_goal) >= 8
    worst_goal = max(d.worst_m for d in with_goal if d.chunks)
    worst_tool = max(d.worst_m for d in without if d.chunks)
    print(
        f"worst deviation: {worst_goal * 100:.2f} cm with the goal, {worst_tool * 100:.2f} cm "
        f"without"
    )
    assert worst_goal <= 0.012
    assert worst_goal < worst_tool


def test_prefix_and_certified_stop_against_the_simulator(sim_env) -> None:
    """What prefix admission certifies (2 executed steps, then c6's stop) against what the
    simulated hand does, over 4 chunks (the expert's, 3 noisy) from each of 6 moving push-wall
    and pick-place states. Measured: per-state worsts 0.43-1.81 cm, except 6.71 cm at the
    third pick-place state (the hand at the puck, not reaching its target): the 1 cm sensor
    margin covers the median, not the worst (docs/shield.md "Fidelity")."""
    worst = []
    rng = np.random.default_rng(1)
    for task in ("push-wall", "pick-place"):
        env = sim_env(task)
        for _ in range(3):
            for _ in range(3):
                env.step(env.expert_action())
            chunks = _chunks(env, rng, 4, 20)
            seq = prefix_and_stop(env.embodiment, env.robot_state(), chunks, 2)
            d = tool_path_deviation(env, seq, use_goal=True)
            if d.chunks:
                worst.append(d.worst_m)
    assert len(worst) >= 4
    print(f"prefix + stop: per-state worst deviations (cm) {np.round(np.array(worst) * 100, 2)}")
    assert np.median(worst) <= env.embodiment.sensor_margin_m
    assert max(worst) <= 0.08
