"""Which OpenGL backend MuJoCo renders with, chosen per platform before `mujoco` is imported.

Headless Linux (no X or Wayland display) renders offscreen through EGL; a desktop keeps
MuJoCo's platform default (GLFW, which uses CGL on macOS and WGL on Windows). A `MUJOCO_GL` the
user set always wins; `PYOPENGL_PLATFORM` follows it where PyOpenGL needs the same choice.
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping


def default_gl_backend(platform: str, environ: MutableMapping[str, str]) -> str | None:
    """`egl` on Linux without a display, else None (MuJoCo's own default)."""
    headless = not (environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))
    return "egl" if platform.startswith("linux") and headless else None


def configure_rendering(environ: MutableMapping[str, str] | None = None,
                        platform: str = sys.platform) -> str | None:
    """Set MUJOCO_GL (and PYOPENGL_PLATFORM for egl/osmesa) unless already set; returns it."""
    env = os.environ if environ is None else environ
    backend = env.get("MUJOCO_GL") or default_gl_backend(platform, env)
    if backend is not None:
        env.setdefault("MUJOCO_GL", backend)
        if backend in ("egl", "osmesa"):
            env.setdefault("PYOPENGL_PLATFORM", backend)
    return backend
