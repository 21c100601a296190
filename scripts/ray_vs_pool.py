"""Collect and run level 4 twice, on the local process pool and on the Ray cluster at
$RAY_ADDRESS, and print whether the results are the same (docs/results.md, "Ray backend").

    python -m jepa_shield.ray_loopback --nodes 2 -- python scripts/ray_vs_pool.py OUT

(--collect-only: the collection half alone.)
"""

from __future__ import annotations

import csv
import hashlib
import sys
import time
from pathlib import Path

from jepa_shield.backend import BackendConfig
from jepa_shield.collect import CollectConfig, collect
from jepa_shield.data import DatasetReader
from jepa_shield.eval.level4 import Level4Config, level4_controller, run_level4


def _digest(root: Path) -> str:
    """One hash over every file of a dataset, by relative path."""
    h = hashlib.sha256()
    for f in sorted(p for p in root.rglob("*") if p.is_file()):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _table(path: Path, drop: str | None = None) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k != drop} for r in csv.DictReader(open(path))]


def main(out: Path, level4: bool = True) -> None:
    pool, ray = BackendConfig(workers=2), BackendConfig(kind="ray", workers=0)  # ray: $RAY_ADDRESS
    cfg = CollectConfig(
        suite="mw10", episodes=4, candidate_every=10, k=4, horizon_s=0.5, max_steps=40
    )
    for name, where in (("pool", pool), ("ray", ray)):
        t0 = time.perf_counter()
        r = collect(cfg, out / f"data-{name}", backend=where)
        print(
            f"collect {name}: {r.total_episodes} episodes, {r.policy_steps} + {r.branch_steps} "
            "steps, "
            f"retried {r.retried}, {time.perf_counter() - t0:.1f} s"
        )
    a, b = DatasetReader(out / "data-pool"), DatasetReader(out / "data-ray")
    same = all(a.load_episode(e).equals(b.load_episode(e)) for e in a.episode_indices)
    print(f"datasets: episodes equal {same and a.episode_indices == b.episode_indices}; "
          f"file digests {_digest(out / 'data-pool')} (pool) {_digest(out / 'data-ray')} (ray)")
    if not level4:
        return
    l4 = Level4Config(suite="mw10", episodes=2, configs=("B1", "B3", "B9"),
                      controller=level4_controller(k=4), horizon_s=0.5, max_steps=20, strips=0,
                      workers=2)  # fmt: skip
    for name, where in (("pool", pool), ("ray", ray)):
        t0 = time.perf_counter()
        run_level4(l4, out / f"l4-{name}", where)
        print(f"level 4 {name}: {time.perf_counter() - t0:.1f} s")
    eps = _table(out / "l4-pool/episodes.csv") == _table(out / "l4-ray/episodes.csv")
    lat = "lat p50/p99 ms"
    tab = _table(out / "l4-pool/table.csv", lat) == _table(out / "l4-ray/table.csv", lat)
    print(f"level 4: episodes.csv equal {eps}; table.csv equal but for '{lat}' {tab}")
    for row in _table(out / "l4-ray/table.csv"):
        print("  ", " | ".join(row.values()))


if __name__ == "__main__":
    main(Path(sys.argv[1]), "--collect-only" not in sys.argv)
