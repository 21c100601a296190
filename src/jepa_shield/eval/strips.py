"""Episode strips: camera frames with every candidate's predicted end-effector path drawn on top,
coloured by the shield's verdict, so a reader can see what was proposed, rejected and executed."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jepa_shield.types import CameraModel

REJECTED, ADMISSIBLE, EXECUTED = "#e74c3c", "#2ecc71", "#2e86de"


def project(points: np.ndarray, cam: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """World points [..., 3] -> pixel coordinates [..., 2] and in-front mask [...] (OpenCV)."""
    cam_from_world = np.linalg.inv(cam.world_from_camera)
    p = points @ cam_from_world[:3, :3].T + cam_from_world[:3, 3]
    z = p[..., 2]
    in_front = z > 1e-6
    zs = np.where(in_front, z, 1.0)
    uv = np.stack(
        [cam.intrinsics[0, 0] * p[..., 0] / zs + cam.intrinsics[0, 2],
         cam.intrinsics[1, 1] * p[..., 1] / zs + cam.intrinsics[1, 2]], axis=-1,
    )  # fmt: skip
    return uv, in_front


def episode_strip(frames: Sequence[dict[str, Any]], path: str | Path, title: str = "") -> Path:
    """Write a one-row PNG strip of up to 6 frames; each frame dict holds `rgb` [S, S, 3],
    `camera`, and optionally `paths` [K, H+1, 3], `admissible` [K], `chosen`, `rung`, `t`."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    frames = list(frames)[:6]
    fig = Figure(figsize=(2.2 * len(frames), 2.6))
    axes = np.atleast_1d(fig.subplots(1, len(frames)))
    for ax, fr in zip(axes, frames, strict=True):
        img = fr["rgb"]
        ax.imshow(img, extent=(0, img.shape[1], img.shape[0], 0))
        if "paths" in fr:
            uv, ok = project(fr["paths"], fr["camera"])
            for k in range(uv.shape[0]):
                colour = ADMISSIBLE if fr["admissible"][k] else REJECTED
                if fr.get("chosen") == k:
                    continue
                m = ok[k]
                ax.plot(uv[k, m, 0], uv[k, m, 1], color=colour, lw=0.8, alpha=0.8)
            if fr.get("chosen") is not None:
                c = fr["chosen"]
                ax.plot(uv[c, ok[c], 0], uv[c, ok[c], 1], color=EXECUTED, lw=2.0)
        ax.set_xlim(0, img.shape[1])
        ax.set_ylim(img.shape[0], 0)
        ax.set_title(f"t={fr.get('t', 0):.2f}s {fr.get('rung', '')}", fontsize=7)
        ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
