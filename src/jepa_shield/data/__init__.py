"""Datasets: the LeRobot v3.0 layout writer/reader (crash-safe commits), training windows."""

from jepa_shield.data.episode import CandidateSets, DatasetError, Episode
from jepa_shield.data.lerobot import DatasetInfo, DatasetReader, DatasetWriter

__all__ = [
    "CandidateSets",
    "DatasetError",
    "DatasetInfo",
    "DatasetReader",
    "DatasetWriter",
    "Episode",
]

_WINDOWS = ("SPLITS", "WindowConfig", "WindowDataset", "split_episodes")


def __getattr__(name: str) -> object:
    # The window dataset needs torch; the writer and the collector do not, so import it on use.
    if name in _WINDOWS:
        from jepa_shield.data import windows

        return getattr(windows, name)
    raise AttributeError(f"module 'jepa_shield.data' has no attribute {name!r}")
