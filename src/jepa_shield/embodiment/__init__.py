"""Embodiment specs e_rob, the built-in library, and deterministic forward models."""

from jepa_shield.embodiment.spec import (
    Embodiment,
    EmbodimentError,
    builtin_names,
    load_embodiment,
    parse_embodiment,
)
from jepa_shield.embodiment.trajectory import Trajectory

__all__ = [
    "Embodiment",
    "EmbodimentError",
    "Trajectory",
    "builtin_names",
    "load_embodiment",
    "parse_embodiment",
]
