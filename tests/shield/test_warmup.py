"""The warm-up touches every built-in embodiment and leaves the kernels compiled."""

from __future__ import annotations

from jepa_shield.embodiment import builtin_names
from jepa_shield.shield.warmup import warm_up, warm_up_scene


def test_warm_up_checks_every_builtin_embodiment() -> None:
    seconds = warm_up()
    assert set(seconds) == set(builtin_names())
    assert all(s >= 0 for s in seconds.values())
    assert warm_up_scene().heightmap is not None and warm_up_scene().geofences
