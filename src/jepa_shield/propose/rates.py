"""Run a policy for whole episodes and measure its success and collision rates.

`python -m jepa_shield.propose.rates --suite mw10 --per-task 10` (or a robosuite suite, `rs-panda`,
`rs-ur5e`, `rs-omron`) prints the base policy's rates per task and overall (about a minute on one
core with rendering off).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from jepa_shield.propose.base_policy import ImperfectExpert, PerturbationConfig
from jepa_shield.sim.registry import simulator_for
from jepa_shield.sim.suite import SUITES, EpisodeSpec, task_episodes


@dataclass(frozen=True)
class RolloutResult:
    task: str
    index: int
    seed: int
    success: bool
    collided: bool
    collision_steps: int
    stuck_steps: int
    steps: int
    final_progress: float


def policy_rng(spec: EpisodeSpec) -> np.random.Generator:
    """The base policy's generator for an episode (the same stream the evaluation uses)."""
    return np.random.default_rng([spec.seed, spec.index])


def run_episode(env: Any, policy: Any, spec: EpisodeSpec) -> RolloutResult:
    """One episode of `policy` (reset(env), act(env, obs)) on `env` (a MetaWorldEnv)."""
    obs = env.reset(spec)
    policy.reset(env)
    coll = stuck = steps = 0
    progress = 0.0
    while True:
        r = env.step(policy.act(env, obs))
        obs = r.obs
        steps += 1
        coll += r.labels.collision
        stuck += r.labels.stuck
        progress = r.labels.progress
        if r.done:
            break
    return RolloutResult(spec.task, spec.index, spec.seed, bool(r.info["episode_success"]),
                         coll > 0, coll, stuck, steps, progress)


def measure_rates(suite: str = "mw10", per_task: int = 10, preset: str = "default",
                  seed: int = 0, tasks: tuple[str, ...] | None = None) -> list[RolloutResult]:
    """Episodes of the base policy (perturbation `preset`) on every task of `suite`."""
    from rich.progress import track


    if suite not in SUITES:
        raise KeyError(f"unknown suite {suite!r}; known: {sorted(SUITES)}")
    cfg = PerturbationConfig.preset(preset)
    results = []
    for task in track(tasks or SUITES[suite], description=f"{suite} / {preset}"):
        env = _fast_env(suite, task)
        try:
            for spec in task_episodes(suite, task, per_task, seed):
                results.append(run_episode(env, ImperfectExpert(cfg, policy_rng(spec)), spec))
        finally:
            env.close()
    return results


def _fast_env(suite: str, task: str) -> Any:
    """The suite's simulator (sim.registry) without rendering: labels and state only."""
    return simulator_for(suite).make_env(task, {"render": False, "depth": False})


def summarise(results: list[RolloutResult]) -> dict[str, tuple[float, float, int]]:
    """task -> (success rate, collision rate, episodes), plus "all"."""
    out: dict[str, tuple[float, float, int]] = {}
    for task in dict.fromkeys(r.task for r in results):
        rs = [r for r in results if r.task == task]
        out[task] = (
            float(np.mean([r.success for r in rs])),
            float(np.mean([r.collided for r in rs])),
            len(rs),
        )
    out["all"] = (float(np.mean([r.success for r in results])),
                  float(np.mean([r.collided for r in results])), len(results))
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--suite", default="mw10")
    p.add_argument("--per-task", type=int, default=10)
    p.add_argument("--preset", default="default")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    res = measure_rates(a.suite, a.per_task, a.preset, a.seed)
    for task, (s, c, n) in summarise(res).items():
        print(f"{task:18s} success {s:6.1%}  collision {c:6.1%}  (n={n})")
    print(f"{len(res)} episodes in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
