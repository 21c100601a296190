"""The base policy's success and collision rates on the robosuite suites.

`python -m jepa_shield.sim.robosuite_rollout --suite rs-panda --per-task 10` (or
`jepa-shield bench base-policy --suite rs-panda`) prints them per task and overall; the episodes
and the policy's random streams are those of `sim.rollout` (Meta-World), so the numbers are
comparable in kind.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from jepa_shield.sim.rollout import EpisodeResult, policy_rng, run_episode, summarise
from jepa_shield.sim.suite import ROBOSUITE_SUITE_ROBOT, SUITES, task_episodes


def measure_rates(suite: str = "rs-panda", per_task: int = 10, preset: str = "default",
                  seed: int = 0, tasks: tuple[str, ...] | None = None) -> list[EpisodeResult]:
    """Episodes of the base policy (perturbation `preset`) on every task of a robosuite suite."""
    from rich.progress import track

    from jepa_shield.propose.base_policy import ImperfectExpert, PerturbationConfig
    from jepa_shield.sim.robosuite_env import PRESETS, RobosuiteEnv

    if suite not in ROBOSUITE_SUITE_ROBOT:
        raise KeyError(f"unknown robosuite suite {suite!r}; known: {sorted(ROBOSUITE_SUITE_ROBOT)}")
    cfg = PerturbationConfig.preset(preset)
    sim_cfg = replace(PRESETS["fast"], robot=ROBOSUITE_SUITE_ROBOT[suite])
    results = []
    for task in track(tasks or SUITES[suite], description=f"{suite} / {preset}"):
        with RobosuiteEnv(task, sim_cfg) as env:
            for spec in task_episodes(suite, task, per_task, seed):
                results.append(run_episode(env, ImperfectExpert(cfg, policy_rng(spec)), spec))
    return results


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--suite", default="rs-panda")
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
