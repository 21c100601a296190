"""Embodiment specs e_rob, the built-in library, and deterministic forward models."""

from jepa_shield.embodiment.embedding import EMBEDDING_DIM, embed
from jepa_shield.embodiment.forward import (
    ForwardConfig,
    Terrain,
    continue_rollout,
    ee_position,
    link_spheres,
    rest_state,
    rollout,
)
from jepa_shield.embodiment.spec import (
    Embodiment,
    EmbodimentError,
    builtin_names,
    load_embodiment,
    parse_embodiment,
)
from jepa_shield.embodiment.trajectory import Trajectory

__all__ = [
    "EMBEDDING_DIM",
    "Embodiment",
    "EmbodimentError",
    "ForwardConfig",
    "Terrain",
    "Trajectory",
    "builtin_names",
    "continue_rollout",
    "ee_position",
    "embed",
    "link_spheres",
    "load_embodiment",
    "parse_embodiment",
    "rest_state",
    "rollout",
]
