"""The warm-up touches every built-in embodiment and leaves the kernels compiled."""

from __future__ import annotations

from jepa_shield.embodiment import builtin_names
from jepa_shield.shield.warmup import warm_up, warm_up_scene


def test_warm_up_checks_every_builtin_embodiment() -> None:
    seconds = warm_up()
    assert set(seconds) == set(builtin_names())
    assert all(s >= 0 for s in seconds.values())
    assert warm_up_scene().heightmap is not None and warm_up_scene().geofences


def test_warm_up_compiles_every_kernel_the_shield_calls() -> None:
    """In a fresh process (so that nothing else compiled them first), the warm-up leaves every
    kernel that Python code calls compiled, including the tight-allowance path's."""
    import subprocess
    import sys

    code = (
        "import numba\n"
        "from jepa_shield.shield import warmup, kernels as s\n"
        "from jepa_shield.embodiment import kernels as e\n"
        "warmup.warm_up()\n"
        "names = ['s.' + n for n in ('bilinear', 'curvature', 'field_values', 'finite_rows', "
        "'midpoint_deviation',"
        " 'self_collision_margin',"
        " 'rate_margin', 'swept_margin', 'to_base_frame', 'zmp_margin')]\n"
        "names += ['e.' + n for n in ('arm_track', 'frames_batch', 'integrate_se2', 'place')]\n"
        "print(' '.join(n for n in names if not eval(n).signatures))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=600
    )
    assert out.stdout.strip() == "", f"not compiled by the warm-up: {out.stdout}"
