"""Compile the shield's kernels ahead of the first control step.

numba compiles each kernel on its first call and caches the machine code (next to the sources,
or in NUMBA_CACHE_DIR); a fresh install would otherwise pay that on a robot's first
`Shield.check`. `warm_up` checks one small candidate set per built-in embodiment in a scene that
exercises every kernel, and `make install` runs it once.
"""

from __future__ import annotations

import time

import numpy as np

from jepa_shield.embodiment import builtin_names, forward, load_embodiment
from jepa_shield.shield.scene import Heightmap, Scene
from jepa_shield.shield.shield import Shield
from jepa_shield.types import ActionChunks


def warm_up_scene() -> Scene:
    """Boxes, a heightmap and a convex geofence: every compiled path of c1..c8."""
    x = np.linspace(-4.0, 4.0, 9)
    heights = Heightmap.create(np.zeros((9, 9)) + 0.01 * x[None], (-4.0, -4.0), 1.0)
    fence = np.array([[-3.5, -3.5], [3.5, -3.5], [3.5, 3.5], [-3.5, 3.5]])
    return Scene.from_boxes(
        [((1.5, 1.5, 0.3), (0.2, 0.2, 0.3))],
        [-4.0, -4.0, -0.5],
        [4.0, 4.0, 2.5],
        0.0,
        heightmap=heights,
        geofences=[fence],
    )


def warm_up() -> dict[str, float]:
    """Run one Shield.check per built-in embodiment; seconds per embodiment (the first one
    includes compiling, or loading the cache)."""
    scene, rng = warm_up_scene(), np.random.default_rng(0)
    seconds = {}
    for name in builtin_names():
        emb = load_embodiment(name)
        actions = 0.05 * rng.standard_normal((2, 4, emb.mask.shape[0])) * emb.mask
        t0 = time.perf_counter()
        shield, state = Shield(emb), forward.rest_state(emb)
        shield.check(state, ActionChunks(actions, emb.dt, emb.mask), scene, 2)
        # The tight allowance runs only for failures it might lift, which a given scene may
        # not produce: compile it directly.
        shield._tight_allowance(shield.trajectory(state, actions, scene))
        seconds[name] = time.perf_counter() - t0
    return seconds
