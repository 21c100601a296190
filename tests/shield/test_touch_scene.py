"""Per-sphere graze surfaces (c1): a graze surface is relaxed only for the embodiment's touch
spheres; every other sphere sees it as a full obstacle."""

from __future__ import annotations

import numpy as np
import pytest
from shieldkit import base_spec

from jepa_shield.embodiment import forward
from jepa_shield.embodiment.spec import parse_embodiment
from jepa_shield.shield import Scene, Shield, ShieldConfig
from jepa_shield.shield.checks import CheckContext, SweepConfig, c1_collision
from jepa_shield.types import ACTION_DIM, ActionChunks, InputError, RobotState

RELAX = 0.05
# A graze surface's face at x = 1, from the floor to 0.25 m: only the low sphere can reach it.
GRAZE = ([1.5, 0.0, 0.125], [0.5, 3.0, 0.125])
LO, HI = [-4.0, -4.0, -0.1], [4.0, 4.0, 2.0]


def _emb(low_touches: bool):
    spheres = [{"link": "base", "pos": [0.0, 0.0, 0.1], "radius": 0.1, "touch": low_touches},
               {"link": "base", "pos": [0.0, 0.0, 0.45], "radius": 0.1}]
    d = base_spec()
    d["geometry"] = dict(d["geometry"], spheres=spheres)
    return parse_embodiment(d)


def _state(x: float) -> RobotState:
    z = np.zeros(0)
    return RobotState(0.0, z, z, np.array([x, 0.0, 0.0]), np.zeros(3), np.zeros(3), np.zeros(3))


def _hold(emb, k: int = 1) -> ActionChunks:
    return ActionChunks(np.zeros((k, 4, ACTION_DIM)), emb.dt, emb.mask)


def test_graze_boxes_are_full_in_the_scene_and_relaxed_in_its_touch_scene() -> None:
    scene = Scene.from_boxes([], LO, HI, 0.0, graze=[GRAZE], graze_relax_m=RELAX)
    p = np.array([[0.9, 0.0, 0.1]])
    assert scene.clearance(p)[0] == pytest.approx(0.1)
    assert scene.touch is not None and scene.touch.clearance(p)[0] == pytest.approx(0.1 + RELAX)
    assert Scene.from_boxes([GRAZE], LO, HI, 0.0).touch is None
    with pytest.raises(InputError, match="graze_relax_m"):
        Scene.from_boxes([], LO, HI, 0.0, graze=[GRAZE], graze_relax_m=-0.01)


@pytest.mark.parametrize("compiled", [True, False])
def test_only_touch_spheres_may_graze(compiled: bool) -> None:
    """The low sphere 3 cm into the graze surface: admitted when it is a touch sphere (the
    surface is 5 cm relaxed for it), rejected when it is not, and rejected when the surface is
    an ordinary obstacle; 6 cm in (beyond the relaxation) always rejected."""
    graze = Scene.from_boxes([], LO, HI, 0.0, graze=[GRAZE], graze_relax_m=RELAX, flat_ground_z=0.0)
    solid = Scene.from_boxes([GRAZE], LO, HI, 0.0, flat_ground_z=0.0)
    cfg = ShieldConfig(escape=False, sweep=SweepConfig(compiled=compiled))
    cases = [(True, graze, 0.93, True), (False, graze, 0.93, False), (True, solid, 0.93, False),
             (True, graze, 0.96, False)]
    for touches, scene, x, want in cases:
        emb = _emb(touches)
        v = Shield(emb, cfg).check(_state(x), _hold(emb), scene, 1, 0.0)
        got = bool(v.admissible[0])
        assert got is want, (touches, scene.touch is not None, x, v.reasons[0])


def test_the_high_sphere_sees_a_graze_surface_at_its_height_in_full() -> None:
    """A touch sphere does not lend its relaxation to the rest of the body."""
    high = ([1.5, 0.0, 0.45], [0.5, 3.0, 0.1])  # a graze surface at the high sphere's height
    scene = Scene.from_boxes([], LO, HI, 0.0, graze=[high], graze_relax_m=RELAX)
    emb = _emb(True)
    traj = forward.rollout(emb, _state(0.93), _hold(emb).actions, emb.dt)
    r = c1_collision(traj, CheckContext(emb, scene))
    assert not r.passed[0]
    assert r.margin[0] == pytest.approx((1.0 - 0.93) - 0.1 - emb.sensor_margin_m)
