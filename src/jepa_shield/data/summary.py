"""Per-task summary of a dataset: episodes, success, collisions, decision-relevant candidate
sets."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

from jepa_shield.data.lerobot import DatasetReader


def summarize(root: str | Path) -> dict[str, dict[str, Any]]:
    """task -> {episodes, frames, success, collided, stuck, sets, mixed, mixed_collision};
    "all" too.

    Rates are fractions of episodes; "mixed" is the fraction of candidate sets in which some
    but not all candidates collide or get stuck within the horizon (decision relevance).
    """
    r = DatasetReader(root)
    acc: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    for e in r.episode_indices:
        m = r.meta(e)
        for key in (r.tasks[int(m["task_index"])], "all"):
            a = acc[key]
            a["episodes"] += 1
            a["frames"] += int(m["length"])
            a["success"] += bool(m["success"])
            a["collided"] += bool(m["collided"])
            a["stuck"] += bool(m["stuck"])
            a["sets"] += int(m["candidates/n_sets"])
            a["mixed"] += int(m["candidates/n_mixed"])
            a["mixed_collision"] += int(m["candidates/n_mixed_collision"])
    out: dict[str, dict[str, Any]] = {}
    for task, a in acc.items():
        n, sets = a["episodes"], a["sets"]
        out[task] = {
            "episodes": int(n), "frames": int(a["frames"]),
            "success": a["success"] / n, "collided": a["collided"] / n, "stuck": a["stuck"] / n,
            "sets": int(sets),
            "mixed": a["mixed"] / sets if sets else float("nan"),
            "mixed_collision": a["mixed_collision"] / sets if sets else float("nan"),
        }  # fmt: skip
    return out


def format_summary(summary: dict[str, dict[str, Any]]) -> str:
    lines = [
        f"{'task':20s} {'eps':>4s} {'steps':>6s} {'succ':>5s} {'coll':>5s} {'stuck':>5s} "
        f"{'sets':>5s} {'mixed':>6s} {'mixC':>6s}"
    ]
    for task in sorted(summary, key=lambda t: (t == "all", t)):
        s = summary[task]
        lines.append(
            f"{task:20s} {s['episodes']:4d} {s['frames']:6d} {s['success']:5.0%} "
            f"{s['collided']:5.0%} "
            f"{s['stuck']:5.0%} {s['sets']:5d} {s['mixed']:6.1%} {s['mixed_collision']:6.1%}"
        )
    return "\n".join(lines)
