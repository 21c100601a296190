"""Success and collision rates of the libero-10 experts, resumable (episodes of tens of seconds).

Runs the scripted expert of each task (`sim/libero_expert.py`) through `ImperfectExpert` with a
perturbation preset ("expert": none, the unperturbed expert; "default": the base policy) from
the task's shipped initial states, appending one JSON line per episode to `--out`; episodes
already there are skipped, so an interrupted run continues where it stopped. `--summary` prints
the per-task table from the file.

Run (in .venv-libero, docs/libero.md):
  nice .venv-libero/bin/python scripts/libero_rates.py --preset expert --states 0:5
  nice .venv-libero/bin/python scripts/libero_rates.py --preset default --states 0:5
  .venv-libero/bin/python scripts/libero_rates.py --preset expert --summary
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from jepa_shield.propose.base_policy import ImperfectExpert, PerturbationConfig
from jepa_shield.propose.rates import policy_rng, run_episode
from jepa_shield.sim.registry import simulator_for
from jepa_shield.sim.suite import SUITES, libero_episode

SUITE = "libero-10"


def _done(out: Path) -> set[tuple[str, int]]:
    if not out.exists():
        return set()
    return {(r["task"], r["state"]) for r in map(json.loads, out.read_text().splitlines()) if r}


def run(preset: str, states: range, tasks: list[int], out: Path) -> None:
    done = _done(out)
    cfg = PerturbationConfig.preset(preset)
    out.parent.mkdir(parents=True, exist_ok=True)
    for ti in tasks:
        task = SUITES[SUITE][ti]
        todo = [s for s in states if (task, s) not in done]
        if not todo:
            continue
        env = simulator_for(SUITE).make_env(task, {"render": False})
        try:
            for state in todo:
                spec = libero_episode(SUITE, task, state)
                t0 = time.perf_counter()
                r = run_episode(env, ImperfectExpert(cfg, policy_rng(spec)), spec)
                row = {"task": task, "task_id": ti, "state": state, "preset": preset,
                       "success": r.success, "collided": r.collided,
                       "collision_steps": r.collision_steps, "stuck_steps": r.stuck_steps,
                       "steps": r.steps, "progress": round(r.final_progress, 3),
                       "wall_s": round(time.perf_counter() - t0, 1)}
                with out.open("a") as f:
                    f.write(json.dumps(row) + "\n")
                print(json.dumps(row), flush=True)
        finally:
            env.close()


def summary(out: Path) -> None:
    rows = [json.loads(x) for x in out.read_text().splitlines() if x]
    print(f"{out}: {len(rows)} episodes")
    print("| task | n | success | collision | mean final progress |\n|---|---|---|---|---|")
    for ti, task in enumerate(SUITES[SUITE]):
        rs = [r for r in rows if r["task"] == task]
        if rs:
            s, c = np.mean([r["success"] for r in rs]), np.mean([r["collided"] for r in rs])
            p = np.mean([r["progress"] for r in rs])
            print(f"| {ti} {task[:48]} | {len(rs)} | {s:.0%} | {c:.0%} | {p:.2f} |")
    if rows:
        print(f"| all | {len(rows)} | {np.mean([r['success'] for r in rows]):.0%} | "
              f"{np.mean([r['collided'] for r in rows]):.0%} | "
              f"{np.mean([r['progress'] for r in rows]):.2f} |")


def task_ids(spec: str) -> list[int]:
    """Task ids from "first:end", "a,b,c" or one id."""
    if ":" in spec:
        return list(range(*(int(x) for x in spec.split(":"))))
    return [int(x) for x in spec.split(",")]


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--preset", default="expert", help="perturbation preset (expert = none)")
    p.add_argument("--states", default="0:5", help="shipped initial states first:end")
    p.add_argument("--tasks", default="0:10", help="libero_10 task ids first:end or a,b,c")
    p.add_argument("--out", type=Path, default=None,
                   help="default reports/libero/rates-PRESET.jsonl")
    p.add_argument("--summary", action="store_true")
    a = p.parse_args(argv)
    out = a.out or Path(f"reports/libero/rates-{a.preset}.jsonl")
    if a.summary:
        summary(out)
        return
    first, end = (int(x) for x in a.states.split(":"))
    run(a.preset, range(first, end), task_ids(a.tasks), out)


if __name__ == "__main__":
    main()
