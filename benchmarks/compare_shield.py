"""Shield speed of this tree against another git revision, measured side by side.

On a shared machine the speed of a core drifts by tens of percent between minutes, so timings
from different sessions cannot be compared. This runs `Shield.check` (K=16, H=16, the problems
of bench_shield.py) for both trees in alternating fresh processes (which tree goes first
alternates), `--rounds` times each. Per embodiment it prints, as the median over rounds, each
tree's median call and fastest call, and the speed-up of each (the ratio within a round, from
two back-to-back processes). The fastest call is the better signal of a code change on a noisy
machine: the medians move with the machine's load. It also asserts that both trees give the
same pass/fail for every candidate and check.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/compare_shield.py --against REV [--rounds 6]

The other revision is checked out with `git worktree` into a temporary folder and imported
through PYTHONPATH (its compiled kernels go to its own cache, so the first round warms it up).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

ROOT = Path(__file__).resolve().parents[1]


def worker(reps: int) -> None:
    """Time `Shield.check` of whichever jepa_shield is importable; one JSON line on stdout."""
    import numpy as np

    from bench_shield import H_EXEC, make_candidates, make_scene
    from jepa_shield.embodiment import builtin_names, forward, load_embodiment
    from jepa_shield.shield import Shield
    from jepa_shield.types import ActionChunks

    out = {}
    for name in builtin_names():
        emb = load_embodiment(name)
        state = forward.rest_state(emb)
        scene = make_scene(emb, state)
        cand = ActionChunks(make_candidates(emb, np.random.default_rng(0)), emb.dt, emb.mask)
        shield = Shield(emb)
        passed = shield.check(state, cand, scene, H_EXEC).passed
        cpu = []
        for _ in range(reps):
            c0 = time.process_time()
            shield.check(state, cand, scene, H_EXEC)
            cpu.append(time.process_time() - c0)
        out[name] = {"median": 1e3 * statistics.median(cpu), "fastest": 1e3 * min(cpu),
                     "passed": passed.astype(int).tolist()}
    print(json.dumps(out))


def _run(src: Path, reps: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src)}
    done = subprocess.run([sys.executable, __file__, "--worker", "--reps", str(reps)], env=env,
                          check=True, capture_output=True, text=True, cwd=ROOT / "benchmarks")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", help="git revision to compare with (e.g. HEAD~3)")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--reps", type=int, default=60,
                    help="Shield.check calls per embodiment and process")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args.reps)
        return
    if not args.against:
        ap.error("--against REV is required")
    with tempfile.TemporaryDirectory() as tmp:
        other = Path(tmp) / "other"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(other),
                        args.against], check=True)
        try:
            _run(other / "src", 1)  # compile the other tree's kernels into its own cache
            rounds = []  # (other tree's result, this tree's) per round
            # Alternate which tree goes first, so drift favours neither.
            for r in range(args.rounds):
                trees = (other / "src", ROOT / "src")[:: 1 if r % 2 == 0 else -1]
                first, second = (_run(tree, args.reps) for tree in trees)
                rounds.append((first, second) if r % 2 == 0 else (second, first))
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(other)],
                           check=False)
    print(f"Shield.check, K=16, H=16, CPU ms; {args.rounds} rounds of alternating processes, "
          f"{args.reps} calls each; "
          f"this tree vs {args.against}")
    print(f"{'embodiment':22s} {'median call':>15s} {'fastest call':>15s} "
          f"{'speed-up: median':>17s} {'fastest':>8s}")
    for name in rounds[0][0]:
        old, new = [r[0][name] for r in rounds], [r[1][name] for r in rounds]
        if any(o["passed"] != n["passed"] for o, n in zip(old, new, strict=True)):
            raise SystemExit(f"{name}: verdicts differ between the two trees")
        cols = []
        for key in ("median", "fastest"):
            cols += [statistics.median(x[key] for x in old), statistics.median(x[key] for x in new)]
        gain = [statistics.median(o[key] / n[key] for o, n in zip(old, new, strict=True))
                for key in ("median", "fastest")]
        print(f"{name:22s} {cols[0]:6.2f} -> {cols[1]:5.2f} {cols[2]:6.2f} -> {cols[3]:5.2f} "
              f"{gain[0]:16.2f}x {gain[1]:7.2f}x")
    print(f"CPU ms, medians over rounds; speed-up = {args.against} / this tree within each round; "
          "same verdicts")


if __name__ == "__main__":
    main()
