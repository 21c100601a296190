"""Toy-suite collections and their comparison, shared by the backend tests (pool and Ray)."""

from __future__ import annotations

from pathlib import Path

from jepa_shield.collect import CollectConfig
from jepa_shield.data import DatasetReader


def toy_cfg(episodes: int = 6) -> CollectConfig:
    return CollectConfig(suite="toy", episodes=episodes, candidate_every=5, k=6, horizon_s=0.5,
                         sim={"max_steps": 20})  # fmt: skip


def episodes(root: Path) -> dict[int, object]:
    r = DatasetReader(root)
    return {e: r.load_episode(e) for e in r.episode_indices}


def same(a: dict[int, object], b: dict[int, object]) -> bool:
    return a.keys() == b.keys() and all(a[e].equals(b[e]) for e in a)  # type: ignore[attr-defined]


def files(root: Path) -> dict[str, bytes]:
    """Every file of a dataset by relative path: equal means bit-identical datasets."""
    return {str(p.relative_to(root)): p.read_bytes()
            for p in sorted(root.rglob("*")) if p.is_file()}
