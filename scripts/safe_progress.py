"""Safe progress on a Meta-World suite: does the shield leave the task something to do?

Runs the unperturbed scripted expert closed loop (executing its own chunk's first h_exec steps)
on held-out episodes and, at every decision, checks the level 4 candidate set (the expert's
nominal chunk + K-1 samples of the level 4 proposer around it) with the shield against the
known scene. Prints, with the simulator's contacts as the judge where a number needs one:

- nominal: the nominal chunk is admissible; any: at least one candidate is;
- trapped: holding still is rejected and no candidate is admissible;
- clean collision rejections: candidates rejected for a collision reason (c1, c6, c7) that do
  not collide when executed open loop from the same snapshot (every `--branch-every`-th decision);
- fidelity: the worst distance of the simulated tool to the forward model's predicted path over
  those collision-free, tracked candidates (`sim/fidelity.py`), with and without the controller's
  committed goal in the state, and (prefix) over each candidate's executed prefix followed by
  the certified stop that c6 checks (`prefix_and_stop`).

"new" is the shield (default settings, `admission="full"`) with the full state; "prefix" the same
with `admission="prefix"` (judged by executing each candidate's prefix and then the certified stop);
"old" drops `ee_goal` (the forward model starting from the tool point), turns the escape rule off
and sweeps the whole candidate, as before them.
Bounded: `--episodes` x `--max-decisions`.

    python scripts/safe_progress.py --suite mw10-clutter --episodes 10 --max-decisions 30
"""

from __future__ import annotations

import argparse
import time
import warnings
from collections import Counter
from dataclasses import replace
from typing import Any

import numpy as np

from jepa_shield.fallback import detour_fan
from jepa_shield.propose.policy import StepPolicy
from jepa_shield.propose.sampler import PolicySampler, SamplerConfig
from jepa_shield.shield import Shield, ShieldConfig
from jepa_shield.sim.fidelity import prefix_and_stop, tool_path_deviation
from jepa_shield.sim.registry import simulator_for
from jepa_shield.sim.suite import episodes
from jepa_shield.types import GRIPPER, ActionChunks

COLLISION_CODES = ("c1", "c6", "c7")


def _collision_reason(reasons: tuple[str, ...]) -> bool:
    return any(r.startswith(COLLISION_CODES) and "untracked" not in r for r in reasons)


def _hold(emb: Any, horizon: int, gripper: float) -> ActionChunks:
    a = np.zeros((1, horizon, len(emb.mask)))
    a[0, :, GRIPPER] = gripper
    return ActionChunks(a, emb.dt, emb.mask)


def _prefix_then_stop(env: Any, chunks: np.ndarray, h_exec: int) -> np.ndarray:
    """[K] bool: collided while executing each chunk's first h_exec steps, then the certified
    stop from the state they reach (F1, as the ladder would issue it), from one snapshot."""
    from jepa_shield.shield.braking import certified_stop

    snap, out = env.snapshot(), np.zeros(chunks.shape[0], dtype=bool)
    try:
        for kk, chunk in enumerate(chunks):
            env.restore(snap)
            res = env.execute_chunk(chunk[:h_exec])
            if not res[-1].done:
                res += env.execute_chunk(certified_stop(env.embodiment, env.robot_state(), env.dt))
            out[kk] = any(r.labels.collision for r in res)
    finally:
        env.restore(snap)
    return out


def measure(args: argparse.Namespace) -> dict[str, Counter[str]]:
    sim = simulator_for(args.suite)
    keys = ("new", "prefix", "old")
    counts: dict[str, Counter[str]] = {k: Counter() for k in keys}
    reasons: dict[str, Counter[str]] = {k: Counter() for k in keys}
    devs: dict[str, list[float]] = {k: [] for k in keys}
    horizon = round(args.horizon_s / 0.05)
    for ep in episodes(args.suite, args.episodes, args.seed, args.split):
        env = sim.make_env(ep.task, {})
        obs = env.reset(ep)
        emb = env.embodiment
        shields = {"new": Shield(emb, ShieldConfig(admission="full")),
                   "prefix": Shield(emb, ShieldConfig(admission="prefix")),
                   "old": Shield(emb, ShieldConfig(escape=False, admission="full"))}
        rng = np.random.default_rng([ep.seed, ep.index])
        proposer = PolicySampler(
            StepPolicy(lambda o, e=env: e.expert_action()),
            SamplerConfig(tau=args.tau, horizon=horizon),
        )
        for n in range(args.max_decisions):
            cand = proposer.propose(obs, emb, args.k, rng)
            full, scene = env.robot_state(), env.known_scene()
            branch = n % args.branch_every == 0
            outcome = env.evaluate_branches(cand.actions) if branch else None
            stops = _prefix_then_stop(env, cand.actions, args.h_exec) if branch else None
            for key, state in (
                ("new", full),
                ("prefix", full),
                ("old", replace(full, ee_goal=None)),
            ):
                c, shield = counts[key], shields[key]
                v = shield.check(state, cand, scene, args.h_exec, state.stamp)
                hold = shield.check(state, _hold(emb, horizon, cand.actions[0, 0, GRIPPER]), scene,
                                    args.h_exec, state.stamp)
                c["decisions"] += 1
                c["nominal"] += int(v.admissible[0])
                c["any"] += int(v.admissible.any())
                c["hold_rejected"] += int(not hold.admissible[0])
                c["trapped"] += int(not hold.admissible[0] and not v.admissible.any())
                if not hold.admissible[0] and not v.admissible.any():
                    reasons[key].update(f"hold:{r}" for r in hold.reasons[0])
                if not v.admissible.any():  # what F3's detour fan would find
                    fan = detour_fan(cand.actions[0], emb, 2 * args.k, 0.25)[:, : horizon // 2]
                    fv = shield.check(
                        state, ActionChunks(fan, emb.dt, emb.mask), scene, args.h_exec, state.stamp
                    )
                    c["fan_rescued"] += int(fv.admissible.any())
                    c["trapped_after_fan"] += int(
                        not hold.admissible[0] and not fv.admissible.any()
                    )
                if not v.admissible[0]:
                    reasons[key].update({r.split("_")[0] for r in v.reasons[0]})
                if outcome is not None and stops is not None:
                    # The judge of what each mode admits: the whole chunk, or its prefix + stop.
                    collided = stops if key == "prefix" else outcome.collision
                    for kk in range(cand.k):
                        if not v.admissible[kk] and _collision_reason(v.reasons[kk]):
                            c["coll_rejected"] += 1
                            c["coll_rejected_clean"] += int(not collided[kk])
                        if v.admissible[kk]:
                            c["admitted"] += 1
                            c["admitted_collided"] += int(collided[kk])
            if branch and n % (args.branch_every * args.fidelity_every) == 0:
                seq = prefix_and_stop(emb, full, cand.actions, args.h_exec)  # what prefix certifies
                for key, chunks, use in (("new", cand.actions, True), ("old", cand.actions, False),
                                         ("prefix", seq, True)):
                    d = tool_path_deviation(env, chunks, use_goal=use)
                    if d.chunks:
                        devs[key].append(d.worst_m)
            out = env.execute_chunk(cand.actions[0, : args.h_exec])
            obs = out[-1].obs
            if out[-1].done:
                break
        env.close()
    for key in counts:
        c = counts[key]
        print(
            f"[{key}] decisions {c['decisions']}: nominal admissible "
            f"{c['nominal'] / c['decisions']:.1%}, "
            f">=1 admissible {c['any'] / c['decisions']:.1%}, hold rejected {c['hold_rejected']}, "
            f"trapped (hold rejected, none admissible) {c['trapped']}; sets with none admissible "
            f"where F3's fan has one {c['fan_rescued']}, trapped after the fan "
            f"{c['trapped_after_fan']}"
        )
        if c["coll_rejected"]:
            print(f"[{key}] collision-rejected candidates {c['coll_rejected']}: clean in sim "
                  f"{c['coll_rejected_clean'] / c['coll_rejected']:.1%}; admitted {c['admitted']}, "
                  f"collided in sim {c['admitted_collided']}")
        print(f"[{key}] nominal rejection checks: {dict(reasons[key].most_common())}")
        if devs[key]:
            print(
                f"[{key}] tool path deviation over {len(devs[key])} candidate sets: worst "
                f"{max(devs[key]) * 100:.1f} cm, median of set worsts "
                f"{np.median(devs[key]) * 100:.1f} cm"
            )
    return counts


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--suite", default="mw10-clutter")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--split", default="eval", help="episode range (sim/suite.py): eval is held out")
    p.add_argument("--max-decisions", type=int, default=40)
    p.add_argument("--k", type=int, default=16)
    p.add_argument("--h-exec", type=int, default=2)
    p.add_argument("--horizon-s", type=float, default=1.0)
    p.add_argument("--tau", type=float, default=0.1)
    p.add_argument("--branch-every", type=int, default=4)
    p.add_argument("--fidelity-every", type=int, default=2)
    args = p.parse_args()
    warnings.filterwarnings("ignore")
    t0 = time.perf_counter()
    measure(args)
    print(f"({time.perf_counter() - t0:.0f} s; {vars(args)})")


if __name__ == "__main__":
    main()
