"""LeRobot I/O speed on one core: video decoding (PyAV) beside PNG image features, per frame.

Measures, side by side in one process:
  * decoding an mp4 camera stream (h264, yuv420p, as a LeRobot video feature) with
    `data.video.decode_video`, frames/s at 64x64 and 224x224 (the second a common LeRobot size);
  * decoding the same frames from jepa-shield's PNG image features (`data.lerobot.decode_png`),
    and encoding them (`encode_png`, what a commit costs per frame).
Wall and CPU seconds; the machine may be shared (CPU is steadier).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_lerobot_io.py [--quick]
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from jepa_shield.data.lerobot import decode_png, encode_png
from jepa_shield.data.video import decode_video, encode_video


def frames(n: int, size: int, seed: int = 0) -> np.ndarray:
    """[n, size, size, 3] smooth moving content (a camera-like signal, not noise)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:size, 0:size] / size
    phase = rng.random(3) * 6.28 + np.arange(n)[:, None] * 0.1
    img = 0.5 + 0.3 * np.sin(
        6.28 * (x[None, :, :, None] * 2 + y[None, :, :, None]) + phase[:, None, None, :]
    )
    return (img * 255).astype(np.uint8)


def timed(fn: object, repeats: int) -> tuple[float, float]:
    """Best-of-`repeats` (wall, cpu) seconds of fn()."""
    best_w, best_c = np.inf, np.inf
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()  # type: ignore[operator]
        best_w, best_c = (
            min(best_w, time.perf_counter() - w0),
            min(best_c, time.process_time() - c0),
        )
    return best_w, best_c


def main(quick: bool) -> None:
    n, repeats = (150, 2) if quick else (600, 3)
    with tempfile.TemporaryDirectory() as tmp:
        for size in (64, 224):
            imgs = frames(n, size)
            path = Path(tmp) / f"cam{size}.mp4"
            encode_video(path, imgs, fps=20)
            png = encode_png(imgs)
            times, back = decode_video(path)
            assert back.shape == imgs.shape and len(times) == n
            vw, vc = timed(lambda p=path: decode_video(p), repeats)
            pw, pc = timed(lambda c=png: decode_png(c), repeats)
            ew, ec = timed(lambda i=imgs: encode_png(i), repeats)
            mb = path.stat().st_size / 1e6
            print(
                f"{size}x{size}, {n} frames: video decode {n / vw:8.0f} frames/s wall "
                f"({n / vc:8.0f} cpu), "
                f"png decode {n / pw:8.0f} ({n / pc:8.0f}), png encode {n / ew:8.0f} "
                f"({n / ec:8.0f}); "
                f"mp4 {mb:.2f} MB, png {png.nbytes / 1e6:.2f} MB; video/png decode speed "
                f"{pw / vw:.2f}x"
            )


if __name__ == "__main__":
    main("--quick" in sys.argv)
