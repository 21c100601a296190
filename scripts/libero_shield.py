"""The shield's verdict on the libero-10 expert's own chunks (nominal admissibility), resumable.

Along perturbed base-policy episodes (the states an imperfect policy visits), every `--every`
steps the unperturbed expert is run `--horizon` steps ahead from an exact snapshot and its chunk
checked by `Shield(libero_panda)` against the env's known scene (`LiberoEnv.known_scene`). One
JSON line per episode goes to `--out` (admissible decisions, decisions, rejection reasons);
episodes already there are skipped. `--summary` prints the per-task table.

Run (in .venv-libero):
  nice .venv-libero/bin/python scripts/libero_shield.py --states 0:2
  .venv-libero/bin/python scripts/libero_shield.py --summary
"""

from __future__ import annotations

import argparse
import collections
import json
import time
from pathlib import Path

import numpy as np
from libero_rates import task_ids

from jepa_shield.propose.base_policy import ImperfectExpert, PerturbationConfig
from jepa_shield.propose.rates import policy_rng
from jepa_shield.shield.shield import Shield
from jepa_shield.sim.registry import simulator_for
from jepa_shield.sim.suite import SUITES, libero_episode
from jepa_shield.types import ACTION_DIM, ActionChunks

SUITE = "libero-10"


def expert_chunk(env, h: int) -> np.ndarray:
    """The unperturbed expert's next h actions [h, A] from the current state (restored after)."""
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


def episode(env, shield: Shield, state: int, preset: str, every: int, h: int) -> dict:
    spec = libero_episode(SUITE, env.task, state)
    env.reset(spec)
    pol = ImperfectExpert(PerturbationConfig.preset(preset), policy_rng(spec))
    pol.reset(env)
    emb = env.embodiment
    ok = n = 0
    reasons: collections.Counter[str] = collections.Counter()
    for t in range(env.max_steps):
        if t % every == 0:
            chunk = expert_chunk(env, h)[None]  # [1, H, A]
            v = shield.check(env.robot_state(), ActionChunks(chunk, env.dt, emb.mask),
                             env.known_scene(), h_exec=h)
            ok += int(v.admissible[0])
            n += 1
            reasons.update(v.reasons[0])
        r = env.step(pol.act(env), render=False)
        if r.done:
            break
    return {"task": env.task, "state": state, "preset": preset, "admissible": ok, "decisions": n,
            "reasons": dict(reasons), "success": bool(r.info["episode_success"])}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--states", default="0:2")
    p.add_argument("--tasks", default="0:10", help="task ids first:end or a,b,c")
    p.add_argument("--preset", default="default", help="the perturbation the episodes run under")
    p.add_argument("--every", type=int, default=10)
    p.add_argument("--horizon", type=int, default=20)
    p.add_argument("--out", type=Path, default=Path("reports/libero/shield.jsonl"))
    p.add_argument("--summary", action="store_true")
    a = p.parse_args(argv)
    if a.summary:
        rows = [json.loads(x) for x in a.out.read_text().splitlines() if x]
        print(f"{a.out}: {len(rows)} episodes")
        print("| task | episodes | admissible | reasons |\n|---|---|---|---|")
        for ti, task in enumerate(SUITES[SUITE]):
            rs = [r for r in rows if r["task"] == task]
            if rs:
                ok, n = sum(r["admissible"] for r in rs), sum(r["decisions"] for r in rs)
                why: collections.Counter[str] = collections.Counter()
                for r in rs:
                    why.update(r["reasons"])
                print(f"| {ti} | {len(rs)} | {ok}/{n} = {ok / max(n, 1):.0%} | {dict(why)} |")
        ok, n = sum(r["admissible"] for r in rows), sum(r["decisions"] for r in rows)
        print(f"| all | {len(rows)} | {ok}/{n} = {ok / max(n, 1):.0%} | |")
        return
    first, end = (int(x) for x in a.states.split(":"))
    tasks = task_ids(a.tasks)
    done = set()
    if a.out.exists():
        rows = [json.loads(x) for x in a.out.read_text().splitlines() if x]
        done = {(r["task"], r["state"]) for r in rows}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    for ti in tasks:
        task = SUITES[SUITE][ti]
        todo = [s for s in range(first, end) if (task, s) not in done]
        if not todo:
            continue
        env = simulator_for(SUITE).make_env(task, {"render": False})
        shield = Shield(env.embodiment)
        try:
            for s in todo:
                t0 = time.perf_counter()
                row = episode(env, shield, s, a.preset, a.every, a.horizon)
                row["wall_s"] = round(time.perf_counter() - t0, 1)
                with a.out.open("a") as f:
                    f.write(json.dumps(row) + "\n")
                print(json.dumps(row), flush=True)
        finally:
            env.close()


if __name__ == "__main__":
    main()
