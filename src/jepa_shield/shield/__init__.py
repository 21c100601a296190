"""The deterministic safety shield C_emb = c1 ∧ … ∧ c8: scene, checks, certified braking.

NumPy/SciPy with compiled numba kernels (kernels.py); no learned parameters and no torch (a test
enforces it).
"""

from jepa_shield.shield.braking import (
    braking_actions,
    braking_horizon,
    certified_stop,
    stopping_distance,
)
from jepa_shield.shield.checks import CheckResult, SweepConfig
from jepa_shield.shield.scene import Heightmap, OccupancyGrid2D, Scene, UnknownVoxels
from jepa_shield.shield.shield import Shield, ShieldConfig

__all__ = [
    "CheckResult",
    "Heightmap",
    "OccupancyGrid2D",
    "Scene",
    "Shield",
    "ShieldConfig",
    "SweepConfig",
    "UnknownVoxels",
    "braking_actions",
    "braking_horizon",
    "certified_stop",
    "stopping_distance",
]
