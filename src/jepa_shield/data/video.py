"""Video camera streams of LeRobot datasets, decoded and encoded with PyAV.

A LeRobot v3.0 video feature keeps many episodes back to back in one mp4 per camera and file;
an episode's frames are those with presentation time in [from_timestamp, to_timestamp). Frames
are matched to the data rows by time: row t of an episode is the frame nearest to
from_timestamp + timestamp_t, and one further than `tolerance_s` away is an error (a row
without its frame), as in lerobot's own decoder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jepa_shield.data.episode import DatasetError


def decode_video(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Every frame of a video file: times [F] float64 s and frames [F, H, W, 3] uint8 (RGB)."""
    import av

    times, frames = [], []
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        for frame in container.decode(stream):
            if frame.pts is None or frame.time_base is None:
                raise DatasetError(f"{path}: a frame without a presentation time")
            times.append(float(frame.pts * frame.time_base))
            frames.append(frame.to_ndarray(format="rgb24"))
    if not frames:
        raise DatasetError(f"{path}: no video frames")
    order = np.argsort(times, kind="stable")
    return np.asarray(times)[order], np.stack(frames)[order]


def frames_at(times: np.ndarray, frames: np.ndarray, query: np.ndarray, tolerance_s: float,
              where: str = "video") -> np.ndarray:
    """The frames [Q, H, W, 3] nearest to the query times [Q] (each within `tolerance_s`)."""
    right = (
        np.clip(np.searchsorted(times, query), 1, len(times) - 1)
        if len(times) > 1
        else np.zeros(len(query), int)
    )
    left = np.maximum(right - 1, 0)
    pick = np.where(np.abs(times[left] - query) <= np.abs(times[right] - query), left, right)  # [Q]
    gap = np.abs(times[pick] - query)
    if np.any(gap > tolerance_s):
        worst = int(np.argmax(gap))
        raise DatasetError(f"{where}: no frame within {tolerance_s} s of t = {query[worst]:.4f} s "
                           f"(nearest {times[pick[worst]]:.4f} s)")  # fmt: skip
    return frames[pick]


def encode_video(path: str | Path, frames: np.ndarray, fps: int, codec: str = "libx264") -> None:
    """Write frames [F, H, W, 3] uint8 as a yuv420p video at `fps` (H and W even)."""
    import av

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as container:
        stream: av.VideoStream = container.add_stream(codec, rate=fps)  # type: ignore[assignment]
        stream.width, stream.height = int(frames.shape[2]), int(frames.shape[1])
        stream.pix_fmt = "yuv420p"
        if codec == "libx264":
            stream.options = {"crf": "18", "g": "2"}
        for img in frames:
            for packet in stream.encode(
                av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
            ):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
