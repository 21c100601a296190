"""A small LeRobot v3.0 dataset in lerobot 0.4's own layout, recorded 'elsewhere' (no jepa-shield
metadata): a Panda with joint-velocity actions, a gripper width in its state, one video camera
with a name of its own, and per-frame success flags. Built with pyarrow, pandas and PyAV."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from jepa_shield.data.video import encode_video

CAMERA = "observation.images.top_rgb"
FPS = 20
SIZE = 32
TASKS = ("stack the red block", "open the drawer")
Q0 = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])

MAPPING = """\
embodiment: panda
camera: observation.images.top_rgb
state: {key: observation.state, joints: [0, 1, 2, 3, 4, 5, 6],
        gripper: {index: 7, open: 0.08, closed: 0.0}}
action: {key: action, type: joint_velocity, columns: [0, 1, 2, 3, 4, 5, 6],
         gripper: {index: 7, open: 0.0, closed: 1.0}}
labels: {success: "frame:next.success", progress: from_success}
"""


def _frames(rng: np.random.Generator, t: int) -> np.ndarray:
    """[T, S, S, 3] smooth moving gradients (video codecs keep them close)."""
    y, x = np.mgrid[0:SIZE, 0:SIZE] / SIZE
    phase = rng.random(3) * 6.28 + np.arange(t)[:, None] * 0.3  # [T, 3]
    img = 0.5 + 0.3 * np.sin(
        3.14 * (x[None, :, :, None] + y[None, :, :, None]) + phase[:, None, None, :]
    )
    return (img * 255).astype(np.uint8)


def write_dataset(
    root: Path, lengths: tuple[int, ...] = (30, 26, 34, 28, 30, 32), seed: int = 0
) -> dict:
    """Write the dataset; returns the source arrays per episode for the tests to compare."""
    rng = np.random.default_rng(seed)
    data_rows: dict[str, list] = {
        k: []
        for k in (
            "observation.state",
            "action",
            "timestamp",
            "frame_index",
            "episode_index",
            "index",
            "task_index",
            "next.success",
        )
    }
    episodes, frames_all, truth = [], [], {}
    start, t0 = 0, 0.0
    for e, t in enumerate(lengths):
        qd = rng.normal(scale=0.3, size=(t, 7))  # rad/s
        q = Q0 + np.cumsum(np.vstack([np.zeros(7), qd[:-1]]) / FPS, axis=0)
        width = np.clip(0.04 + 0.03 * np.sin(np.arange(t) / 5 + e), 0, 0.08)
        grip = (np.arange(t) > t // 2).astype(np.float64)
        state = np.column_stack([q, width]).astype(np.float32)
        action = np.column_stack([qd, grip]).astype(np.float32)
        success = np.zeros(t, bool)
        success[-1] = e % 2 == 0
        frames = _frames(rng, t)
        frames_all.append(frames)
        truth[e] = {"q": state[:, :7], "qd": action[:, :7], "width": width, "grip": grip,
                    "frames": frames, "success": success, "task": TASKS[e % 2]}  # fmt: skip
        for name, col in (("observation.state", state.tolist()), ("action", action.tolist()),
                          ("timestamp", (np.arange(t) / FPS).astype(np.float32).tolist()),
                          ("frame_index", list(range(t))), ("episode_index", [e] * t),
                          ("index", list(range(start, start + t))), ("task_index", [e % 2] * t),
                          ("next.success", success.tolist())):  # fmt: skip
            data_rows[name].extend(col)
        episodes.append({
            "episode_index": e, "tasks": [TASKS[e % 2]], "length": t,
            "data/chunk_index": 0, "data/file_index": 0,
            "dataset_from_index": start, "dataset_to_index": start + t,
            f"videos/{CAMERA}/chunk_index": 0, f"videos/{CAMERA}/file_index": 0,
            f"videos/{CAMERA}/from_timestamp": t0, f"videos/{CAMERA}/to_timestamp": t0 + t / FPS,
            "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
        })  # fmt: skip
        start, t0 = start + t, t0 + t / FPS
    (root / "meta/episodes/chunk-000").mkdir(parents=True)
    (root / "data/chunk-000").mkdir(parents=True)
    schema = pa.schema([
        ("observation.state", pa.list_(pa.float32())), ("action", pa.list_(pa.float32())),
        ("timestamp", pa.float32()), ("frame_index", pa.int64()), ("episode_index", pa.int64()),
        ("index", pa.int64()), ("task_index", pa.int64()), ("next.success", pa.bool_()),
    ])  # fmt: skip
    pq.write_table(
        pa.Table.from_pydict(data_rows, schema=schema), root / "data/chunk-000/file-000.parquet"
    )
    pq.write_table(
        pa.Table.from_pylist(episodes), root / "meta/episodes/chunk-000/file-000.parquet"
    )
    pd.DataFrame({"task_index": [0, 1]}, index=list(TASKS)).to_parquet(root / "meta/tasks.parquet")
    encode_video(root / f"videos/{CAMERA}/chunk-000/file-000.mp4", np.concatenate(frames_all), FPS)
    video_info = {
        "video.height": SIZE,
        "video.width": SIZE,
        "video.codec": "h264",
        "video.pix_fmt": "yuv420p",
        "video.is_depth_map": False,
        "video.fps": FPS,
        "video.channels": 3,
        "has_audio": False,
    }
    scalar = {"shape": [1], "names": None}
    info = {
        "codebase_version": "v3.0", "robot_type": "franka_panda", "total_episodes": len(lengths),
        "total_frames": start, "total_tasks": 2, "chunks_size": 1000, "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200, "fps": FPS, "splits": {"train": f"0:{len(lengths)}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        "features": {
            "observation.state": {"dtype": "float32", "shape": [8],
                                  "names": [f"joint{i}" for i in range(7)] + ["width"]},
            "action": {"dtype": "float32", "shape": [8],
                       "names": [f"qd{i}" for i in range(7)] + ["gripper"]},
            CAMERA: {"dtype": "video", "shape": [SIZE, SIZE, 3],
                     "names": ["height", "width", "channels"], "info": video_info},
            "timestamp": {"dtype": "float32", **scalar},
            "frame_index": {"dtype": "int64", **scalar},
            "episode_index": {"dtype": "int64", **scalar}, "index": {"dtype": "int64", **scalar},
            "task_index": {"dtype": "int64", **scalar}, "next.success": {"dtype": "bool", **scalar},
        },
    }  # fmt: skip
    (root / "meta/info.json").write_text(json.dumps(info, indent=2))
    return truth
