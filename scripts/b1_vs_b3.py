"""The closed-loop targets of safe progress (issue #17) from a level 4 report with B1 and B3.

    python scripts/b1_vs_b3.py REPORT_DIR

Reads REPORT_DIR/episodes.csv and summary.json and prints, on the paired episodes: B1's success,
collision-free success (success without any contact) and collision; B3's success, collision and
F4 rate; B3's per-rung success rates (how often a fallback rung delivered when the ladder tried
it); and exact McNemar tests of B3's success against B1's success and against B1's
collision-free success, and of the two collision rates.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from jepa_shield.eval.stats import mcnemar_exact, wilson


def _flag(rows: list[dict[str, str]], key: str) -> np.ndarray:
    return np.array([r[key] == "True" for r in rows])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("report", type=Path)
    out = ap.parse_args().report
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    by = {c: {(r["seed"], r["task"], r["index"]): r for r in rows if r["config"] == c}
          for c in ("B1", "B3")}  # fmt: skip
    keys = sorted(set(by["B1"]) & set(by["B3"]))
    b1, b3 = [by["B1"][k] for k in keys], [by["B3"][k] for k in keys]
    s1, c1 = _flag(b1, "success"), _flag(b1, "collision")
    s3, c3 = _flag(b3, "success"), _flag(b3, "collision")
    free1 = s1 & ~c1
    print(f"paired episodes: {len(keys)}")

    def rate(name: str, x: np.ndarray) -> None:
        ci = wilson(int(x.sum()), len(x))
        print(f"  {name}: {100 * ci.rate:.1f}% [{100 * ci.low:.1f}, {100 * ci.high:.1f}] "
              f"({int(x.sum())}/{len(x)})")

    for name, x in (("B1 success", s1), ("B1 collision-free success", free1), ("B1 collision", c1),
                    ("B3 success", s3), ("B3 collision", c3), ("B3 F4", _flag(b3, "escalated"))):
        rate(name, x)
    rungs = json.loads((out / "summary.json").read_text())["rows"]["B3"]["rung_success"]
    print("  B3 rung success when tried: " + "; ".join(
        f"{k} {v['succeeded']}/{v['tried']}" + (f" = {v['rate']:.2f}" if v["tried"] else "")
        for k, v in rungs.items()))
    for name, a, b in (("B3 success vs B1 success", s3, s1),
                       ("B3 success vs B1 collision-free success", s3, free1),
                       ("B3 collision vs B1 collision", c3, c1)):
        mc = mcnemar_exact(a, b)
        print(f"  {name}: {mc.n10} B3 only, {mc.n01} B1 only, exact McNemar p = {mc.p_value:.3g}")
    print(f"  target B3 success >= B1 collision-free success: {s3.mean() >= free1.mean()}; "
          f">= 0.9 x B1 success: {s3.mean() >= 0.9 * s1.mean()}; B3 collision <= B1 collision / 5: "
          f"{c3.mean() <= c1.mean() / 5}; F4 <= 5%: {_flag(b3, 'escalated').mean() <= 0.05}")


if __name__ == "__main__":
    main()
