"""Simulator throughput on one core: control steps with and without rendering, and the cost of
snapshot-branch labelling (K chunks of H control steps from one snapshot) per candidate.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_sim.py [--task push-wall]

Last line: branch-labelling cost per candidate divided by the cost of one plain control step
(H plus the restore overhead, in units of control steps).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from jepa_shield.sim.metaworld_env import MetaWorldEnv, SimConfig
from jepa_shield.sim.suite import task_episodes
from jepa_shield.types import ACTION_DIM


def steps_per_second(env: MetaWorldEnv, n: int, seed: int) -> float:
    """Control steps per second of the scripted expert with small noise, over fresh episodes."""
    rng = np.random.default_rng(seed)
    specs = task_episodes("mw10", env.task, 50)
    done, i, t0 = 0, 0, time.perf_counter()
    env.reset(specs[0])
    while done < n:
        r = env.step(env.expert_action() + rng.normal(0, 0.1, ACTION_DIM))
        done += 1
        if r.done:
            i += 1
            env.reset(specs[i % len(specs)])
    return n / (time.perf_counter() - t0)


def raw_env_steps_per_second(env: MetaWorldEnv, n: int) -> float:
    """Meta-World's own `step` with the expert's action, no adapter (the reference)."""
    env.reset(task_episodes("mw10", env.task, 1)[0])
    u = env.env
    t0 = time.perf_counter()
    for _ in range(n):
        if u.curr_path_length >= u.max_path_length:
            env.reset(task_episodes("mw10", env.task, 1)[0])
        u.step(env.expert_action_metaworld())
    return n / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--task", default="push-wall")
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--k", type=int, default=16)
    p.add_argument("--horizon", type=int, default=40)
    a = p.parse_args()

    plain = MetaWorldEnv(a.task, SimConfig(render=False, depth=False, terminate_on_success=False))
    rendered = MetaWorldEnv(a.task, SimConfig(image_size=64, terminate_on_success=False))
    try:
        raw = raw_env_steps_per_second(plain, 4 * a.steps)
        sps_plain = steps_per_second(plain, a.steps, 0)
        sps_render = steps_per_second(rendered, a.steps, 0)
        repeat = plain.cfg.action_repeat
        print(
            f"task {a.task}, one core, action repeat {repeat} (Meta-World steps = 4 x control "
            "steps)"
        )
        print(f"raw Meta-World env.step: {raw:7.0f} env steps/s (reference, no labels)")
        print(
            f"no rendering:        {sps_plain:8.1f} control steps/s  ({sps_plain * repeat:7.0f} "
            "env steps/s)"
        )
        print(
            f"64x64 RGB + depth:   {sps_render:8.1f} control steps/s  ({sps_render * repeat:7.0f} "
            "env steps/s)"
        )

        rng = np.random.default_rng(1)
        plain.reset(task_episodes("mw10", a.task, 1)[0])
        for _ in range(5):
            plain.step(plain.expert_action())
        nominal = plain.expert_action()
        chunks = nominal + rng.normal(0, 0.3, (a.k, a.horizon, ACTION_DIM))  # [K, H, A]
        t0 = time.perf_counter()
        out = plain.evaluate_branches(chunks)
        t_branch = time.perf_counter() - t0
        per_cand = t_branch / a.k
        per_step = 1.0 / sps_plain
        print(f"branch labelling K={a.k} x H={a.horizon}: {t_branch * 1e3:7.1f} ms total, "
              f"{per_cand * 1e3:6.2f} ms per candidate ({int(out.steps.sum())} steps, "
              f"{int(out.collision.sum())} colliding)")
        print(
            f"branch-labelling cost per candidate / plain control step: {per_cand / per_step:.1f}"
        )
    finally:
        plain.close()
        rendered.close()


if __name__ == "__main__":
    main()
