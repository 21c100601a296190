"""Collection throughput on one core: rendered env steps/s, episodes/min, snapshot-branch cost.

Measures, side by side in one process on the Meta-World adapter:
  * control steps/s of the base policy with 64x64 RGB + depth rendering, and without rendering
    (one control step = 4 Meta-World env steps);
  * the cost of one candidate's snapshot-branch label (restore, execute H steps unrendered,
    labels), from K=16 x H=40 candidate sets at several states;
  * episodes/min of the full collection loop (trajectory + candidate sets every 20 steps).
The last line is the per-candidate labelling cost in units of one rendered policy step.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_collect.py [--quick]
"""

from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("LP_NUM_THREADS", "1")  # as the collector sets it

import numpy as np

from jepa_shield.collect import CollectConfig, collect_episode, propose_candidates, simulator_for
from jepa_shield.sim.metaworld_env import MetaWorldEnv, SimConfig
from jepa_shield.sim.suite import task_episodes

TASK = "push-wall"


class Clock:
    """Wall and CPU (this process, all threads) seconds: the machine is shared, CPU is steadier."""

    def __enter__(self) -> Clock:
        self.w0, self.c0 = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall, self.cpu = time.perf_counter() - self.w0, time.process_time() - self.c0


def policy_steps_per_s(
    env: MetaWorldEnv, render: bool, steps: int, cfg: CollectConfig
) -> tuple[float, float]:
    """(control steps per wall second, per CPU second) of the base policy."""
    spec = task_episodes("mw10", TASK, 1)[0]
    policy = simulator_for("mw10").make_policy(cfg.perturbation, np.random.default_rng(0))
    obs = env.reset(spec)
    policy.reset(env)
    n = 0
    with Clock() as c:
        while n < steps:
            res = env.step(policy.act(env, obs), render=render)
            obs, n = res.obs, n + 1
            if res.done:
                obs = env.reset(spec)
                policy.reset(env)
    return n / c.wall, n / c.cpu


def candidate_cost_s(
    env: MetaWorldEnv, cfg: CollectConfig, sets: int
) -> tuple[float, float, float]:
    """(wall s, CPU s per labelled candidate, mixed fraction) over `sets` candidate sets."""
    spec = task_episodes("mw10", TASK, 1)[0]
    policy = simulator_for("mw10").make_policy(cfg.perturbation, np.random.default_rng(1))
    rng = np.random.default_rng(2)
    h = round(cfg.horizon_s / env.dt)
    obs = env.reset(spec)
    policy.reset(env)
    wall, cpu, mixed, labelled = 0.0, 0.0, 0, 0
    for _ in range(sets):
        for _ in range(5):  # move on a little between sets
            res = env.step(policy.act(env, obs), render=False)
            obs = res.obs
        with Clock() as c:
            chunks = propose_candidates(env, policy, obs, cfg, h, rng)  # [K, H, A]
            out = env.evaluate_branches(chunks)
        wall, cpu = wall + c.wall, cpu + c.cpu
        labelled += cfg.k
        bad = out.collision | out.stuck
        mixed += int(bad.any() and not bad.all())
    return wall / labelled, cpu / labelled, mixed / sets


def main() -> None:
    quick = "--quick" in sys.argv
    cfg = CollectConfig(k=16, horizon_s=2.0, candidate_every=20)
    env = MetaWorldEnv(TASK, SimConfig(context_frames=1))
    steps = 60 if quick else 200
    r_wall, r_cpu = policy_steps_per_s(env, True, steps, cfg)
    p_wall, p_cpu = policy_steps_per_s(env, False, steps, cfg)
    print("per wall second / per CPU second (the machine is shared: CPU rates are the steadier)")
    print(f"policy control steps/s, 64x64 RGB+depth rendered: {r_wall:6.1f} / {r_cpu:6.1f}  "
          f"(env steps/s {4 * r_wall:.0f} / {4 * r_cpu:.0f})")
    print(f"policy control steps/s, no rendering:              {p_wall:6.1f} / {p_cpu:6.1f}  "
          f"(env steps/s {4 * p_wall:.0f} / {4 * p_cpu:.0f})")
    c_wall, c_cpu, mixed = candidate_cost_s(env, cfg, 2 if quick else 6)
    h = round(cfg.horizon_s / env.dt)
    print(
        f"snapshot-branch labelling (K={cfg.k}, H={h}): {1e3 * c_wall:.0f} / {1e3 * c_cpu:.0f} ms "
        "per candidate, "
        f"{c_wall * cfg.k:.1f} / {c_cpu * cfg.k:.1f} s per set; mixed sets here {mixed:.0%}"
    )
    envs = {t: MetaWorldEnv(t, SimConfig(context_frames=1)) for t in ("push-wall", "door-open")}
    n_eps, n_steps = 0, 0
    with Clock() as c:
        for i in range(1 if quick else 2):
            for task, e in envs.items():
                spec = task_episodes("mw10", task, i + 1)[i]
                ep, _ = collect_episode(e, spec, n_eps, cfg, simulator_for("mw10"), "corner")
                n_eps, n_steps = n_eps + 1, n_steps + ep.length
    print(
        f"full collection loop: {60 * n_eps / c.wall:.2f} / {60 * n_eps / c.cpu:.2f} episodes/min "
        f"({n_steps / n_eps:.0f} steps/episode, sets every {cfg.candidate_every} steps)"
    )
    print(
        f"ratio: one candidate's branch label costs {c_cpu * r_cpu:.1f} rendered policy steps "
        "(CPU time)"
    )


if __name__ == "__main__":
    main()
