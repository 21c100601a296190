"""Which episodes a model saw, so that no evaluation runs on them.

An episode's identity is its task and episode seed: the seed fixes the initial state (and
mw10-clutter's obstacles), so two specs with the same identity are the same scene whatever
suite, suite seed or index produced them. A run directory's `provenance.json` lists, per role,
the episodes the model was trained on (a dataset's train split), selected on (val: epoch choice
and early stopping) and calibrated on (calib: temperatures, conformal threshold), with the named
ranges (sim/suite.py) they came from, the J weights it is scored with, and a checksum of its
weights. `refuse_overlap` is the check an evaluation runs before it starts: fail-closed, a run
without a record is refused too.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from jepa_shield.data.episode import DatasetError

ROLES = ("trained", "selected", "calibrated")
FILE = "provenance.json"
WEIGHT_FILES = ("model.pt", "temperatures.json", "conformal.json", "j_weights.json")


class EpisodeOverlap(DatasetError):
    """An evaluation asked for episodes its model was trained, selected or calibrated on."""


def episode_key(task: str, seed: int) -> str:
    return f"{task}#{int(seed)}"


def dataset_episodes(data_dir: str | Path, split: str, split_seed: int = 0) -> list[dict[str, Any]]:
    """The episodes of one split of a dataset: task, episode seed, per-task index and suite."""
    from jepa_shield.data.lerobot import DatasetReader
    from jepa_shield.data.windows import split_episodes

    reader = DatasetReader(data_dir)
    committed = reader.episode_indices
    out = []
    for p in split_episodes(len(committed), split_seed)[split]:
        row = reader.meta(committed[p])
        cfg = json.loads(row.get("config") or "{}")  # absent in LeRobot datasets recorded elsewhere
        out.append({"task": str(row["tasks"][0]), "seed": int(row.get("seed", -1)),
                    "index": int(cfg.get("task_episode", -1)),
                    "suite": cfg.get("suite")})  # fmt: skip
    return out


def check_disjoint_splits(data_dir: str | Path, split_seed: int = 0) -> None:
    """Refuse a dataset whose test episodes repeat a train/val/calib scene (a dataset collected
    twice over the same range, or pooled from two such collections)."""
    seen: dict[str, str] = {}
    for split in ("train", "val", "calib"):
        seen |= {
            episode_key(e["task"], e["seed"]): split
            for e in dataset_episodes(data_dir, split, split_seed)
        }
    clash = [
        e
        for e in dataset_episodes(data_dir, "test", split_seed)
        if episode_key(e["task"], e["seed"]) in seen
    ]
    if clash:
        raise EpisodeOverlap(
            f"{data_dir}: {len(clash)} test episodes repeat a scene of another split, "
            f"e.g. {clash[0]} (in {seen[episode_key(clash[0]['task'], clash[0]['seed'])]})"
        )


def checksum(run_dir: str | Path) -> str:
    """sha256 over the files that determine the model's outputs (weights, calibration)."""
    h = hashlib.sha256()
    for name in WEIGHT_FILES:
        path = Path(run_dir) / name
        if path.exists():
            h.update(name.encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def load(run_dir: str | Path) -> dict[str, Any]:
    path = Path(run_dir) / FILE
    if not path.exists():
        raise EpisodeOverlap(
            f"{run_dir}: no {FILE}: the episodes this model saw are unknown, so no "
            "evaluation can show it is held out (train it with `jepa-shield train`)"
        )
    rec: dict[str, Any] = json.loads(path.read_text())
    return rec


def record(run_dir: str | Path, role: str, data: dict[str, list[dict[str, Any]]],
           j_weights: dict[str, float] | None = None) -> dict[str, Any]:
    """Add the episodes of `role` ({dataset dir: episodes}) to the run's record; refresh the
    checksum (call after the files it covers are written)."""
    if role not in ROLES:
        raise ValueError(f"role {role!r}: expected one of {ROLES}")
    path = Path(run_dir) / FILE
    rec: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {}
    rec[role] = {str(d): eps for d, eps in data.items()}
    if j_weights is not None:
        rec["j_weights"] = j_weights
    rec["checksum"] = checksum(run_dir)
    path.write_text(json.dumps(rec, indent=1))
    return rec


def describe_episodes(eps: list[dict[str, Any]]) -> str:
    from jepa_shield.sim.suite import range_of

    if not eps:
        return "none"
    idx = sorted(e["index"] for e in eps)
    names = sorted({range_of(i) for i in idx if i >= 0})
    return (
        f"{len(eps)} episodes, range {'/'.join(names) or '?'}, per-task indices {idx[0]}..{idx[-1]}"
    )


def describe(run_dir: str | Path) -> str:
    """One line for a report: the run, its checksum and the episodes of every role."""
    rec = load(run_dir)

    def episodes_of(role: str) -> str:
        return describe_episodes([e for eps in rec.get(role, {}).values() for e in eps])

    roles = "; ".join(f"{role} on {episodes_of(role)}" for role in ROLES)
    return f"`{run_dir}` (sha256 {rec.get('checksum', '?')[:12]}): {roles}"


def refuse_overlap(
    run_dir: str | Path, episodes: Iterable[tuple[str, int]], what: str
) -> dict[str, Any]:
    """Raise `EpisodeOverlap` when any (task, episode seed) is one the run saw in any role (or the
    run has no record, or its files changed since it was recorded); returns the record."""
    rec = load(run_dir)
    if rec.get("checksum") != checksum(run_dir):
        raise EpisodeOverlap(
            f"{run_dir}: model files changed since {FILE} was written (checksum mismatch)"
        )
    seen = {episode_key(e["task"], e["seed"]): role
            for role in ROLES for eps in rec.get(role, {}).values() for e in eps}  # fmt: skip
    clash = [(t, s) for t, s in episodes if episode_key(t, s) in seen]
    if clash:
        t, s = clash[0]
        raise EpisodeOverlap(
            f"{what}: {len(clash)} of its episodes are episodes the model {run_dir} was "
            f"{seen[episode_key(t, s)]} on (first: task {t}, episode seed {s}); evaluate on the "
            "'eval' episode range (sim/suite.py EPISODE_RANGES)"
        )
    return rec
