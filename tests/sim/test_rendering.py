"""The rendering backend is chosen per platform, and the user's MUJOCO_GL always wins."""

from __future__ import annotations

from jepa_shield.sim.rendering import configure_rendering


def test_headless_linux_renders_through_egl() -> None:
    env: dict[str, str] = {}
    assert configure_rendering(env, "linux") == "egl"
    assert env == {"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}


def test_a_desktop_keeps_mujocos_default() -> None:
    for platform, env in (("darwin", {}), ("win32", {}), ("linux", {"DISPLAY": ":0"}),
                          ("linux", {"WAYLAND_DISPLAY": "wayland-0"})):
        before = dict(env)
        assert configure_rendering(env, platform) is None
        assert env == before  # nothing forced


def test_the_users_choice_wins() -> None:
    env = {"MUJOCO_GL": "osmesa"}
    assert configure_rendering(env, "linux") == "osmesa"
    assert env == {"MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}
    env = {"MUJOCO_GL": "glfw", "DISPLAY": ":0"}
    assert configure_rendering(env, "darwin") == "glfw"
    assert "PYOPENGL_PLATFORM" not in env
