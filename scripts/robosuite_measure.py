"""Measurements behind the robosuite specs and adapter (numbers quoted in the report / sources).

For each robot (Panda, UR5e, PandaOmron) on both tasks:
* the shield's verdict on the expert's own chunks: every `every` steps of perturbed base-policy
  episodes, the unperturbed expert is run H = 20 steps ahead from a snapshot and its chunk checked
  by `Shield(emb)` against the env's known scene (fraction admissible, reasons of rejections);
* the simulated arm's joint speeds and accelerations under the expert (max over episodes, as a
  fraction of the spec's limits);
* control steps per second of `RobosuiteEnv.step` with 64x64 RGB + depth rendering.

Run: .venv/bin/python scripts/robosuite_measure.py [--episodes 3]
"""

from __future__ import annotations

import argparse
import collections
import time

import numpy as np

from jepa_shield.propose.base_policy import ImperfectExpert, PerturbationConfig
from jepa_shield.propose.rates import policy_rng
from jepa_shield.shield.shield import Shield
from jepa_shield.sim.robosuite_env import RobosuiteConfig, RobosuiteEnv
from jepa_shield.sim.suite import ROBOSUITE_SUITE_ROBOT, task_episodes
from jepa_shield.types import ACTION_DIM, ActionChunks


def expert_chunk(env: RobosuiteEnv, h: int) -> np.ndarray:
    snap = env.snapshot()
    chunk = np.zeros((h, ACTION_DIM))
    try:
        for i in range(h):
            chunk[i] = env.expert_action()
            if env.step(chunk[i], render=False).done:
                break
    finally:
        env.restore(snap)
    return chunk


def measure(suite: str, episodes: int, every: int, h: int) -> None:
    robot = ROBOSUITE_SUITE_ROBOT[suite]
    for task in ("lift", "lift-obstacle"):
        env = RobosuiteEnv(task, RobosuiteConfig(robot=robot, render=False, depth=False))
        emb = env.embodiment
        shield = Shield(emb)
        vel = np.array([j.vel_limit for j in emb.kinematics.joints])
        acc = np.array([j.acc_limit for j in emb.kinematics.joints])
        ok, n, reasons = 0, 0, collections.Counter()
        qd_max, qdd_max = np.zeros(emb.n_joints), np.zeros(emb.n_joints)
        for spec in task_episodes(suite, task, episodes):
            obs = env.reset(spec)
            pol = ImperfectExpert(PerturbationConfig(), policy_rng(spec))
            pol.reset(env)
            qd_prev = env.robot_state().qd
            for t in range(env.max_steps):
                if t % every == 0:
                    chunk = expert_chunk(env, h)[None]
                    v = shield.check(env.robot_state(), ActionChunks(chunk, env.dt, emb.mask),
                                     env.known_scene(), h_exec=h)
                    ok += int(v.admissible[0])
                    n += 1
                    reasons.update(v.reasons[0])
                r = env.step(pol.act(env, obs))
                obs = r.obs
                qd = env.robot_state().qd
                qd_max = np.maximum(qd_max, np.abs(qd))
                qdd_max = np.maximum(qdd_max, np.abs(qd - qd_prev) / env.dt)
                qd_prev = qd
                if r.done:
                    break
        print(f"{suite:9s} {task:14s} expert chunks admissible {ok}/{n} = {ok / max(n, 1):.0%}; "
              f"rejections {dict(reasons)}")
        print(f"{'':9s} {'':14s} max |qd| / vel_limit {np.round(qd_max / vel, 2).tolist()}; "
              f"max |qdd| / acc_limit (step differences) {np.round(qdd_max / acc, 2).tolist()}")
        env.close()


def steps_per_second(robot: str, steps: int = 100) -> float:
    with RobosuiteEnv("lift", RobosuiteConfig(robot=robot)) as env:
        env.reset(task_episodes(next(s for s, r in ROBOSUITE_SUITE_ROBOT.items() if r == robot),
                                "lift", 1)[0])
        rng = np.random.default_rng(0)
        t0 = time.perf_counter()
        for _ in range(steps):
            a = np.zeros(ACTION_DIM)
            a[3:6] = rng.uniform(-0.05, 0.05, 3)
            if env.step(a).done:
                break
        return steps / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--every", type=int, default=5)
    p.add_argument("--horizon", type=int, default=20)
    p.add_argument("--skip-shield", action="store_true")
    p.add_argument("--skip-speed", action="store_true")
    p.add_argument("--suites", nargs="*", default=[])
    a = p.parse_args()
    for suite, robot in ROBOSUITE_SUITE_ROBOT.items():
        if a.suites and suite not in a.suites:
            continue
        if not a.skip_speed:
            print(f"{robot}: {steps_per_second(robot):.0f} control steps/s with 64x64 RGB + depth")
        if not a.skip_shield:
            measure(suite, a.episodes, a.every, a.horizon)


if __name__ == "__main__":
    main()
