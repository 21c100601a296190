"""Open a jepa-shield dataset with lerobot's own `LeRobotDataset` and check it against the parquet.

Run inside `.venv-lerobot` (`make test-lerobot`): `python scripts/lerobot_check.py DIR`. The ground
truth is read from the dataset's files with pyarrow and PIL alone (not with jepa-shield's reader).
Checked on every frame: state, action, depth, every camera image, the task string and
`meta.get_task_index`; on every item of a DataLoader pass with `delta_timestamps`: the neighbours
and the `_is_pad` flags. Any warning (Python warnings or log records at WARNING and above) fails.
Exit status 0 only if every check holds.
"""

from __future__ import annotations

import io
import json
import logging
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from PIL import Image


class _Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.records: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(f"{record.name}: {record.getMessage()}")


def ground_truth(root: Path) -> dict:
    """Every data column by global index, decoded from the parquet files (paths in order)."""
    info = json.loads((root / "meta/info.json").read_text())
    cols: dict[str, list] = {}
    for path in sorted((root / "data").glob("*/*.parquet")):
        for name, values in pq.read_table(path).to_pydict().items():
            cols.setdefault(name, []).extend(values)
    gt: dict[str, np.ndarray] = {}
    for name, feat in info["features"].items():
        if feat["dtype"] == "image":
            gt[name] = np.stack(
                [np.asarray(Image.open(io.BytesIO(v["bytes"])).convert("RGB")) for v in cols[name]]
            )
        else:
            gt[name] = np.asarray(cols[name], dtype=feat["dtype"])
    assert np.array_equal(gt["index"], np.arange(len(gt["index"]))), "index is not the row position"
    tasks = pq.read_table(root / "meta/tasks.parquet").to_pandas()
    gt["task"] = np.asarray(
        [tasks.index[list(tasks.task_index).index(i)] for i in gt["task_index"]]
    )
    return {"info": info, "cols": gt}


def episode_bounds(gt: dict[str, np.ndarray]) -> dict[int, tuple[int, int]]:
    out = {}
    for e in np.unique(gt["episode_index"]):
        rows = np.flatnonzero(gt["episode_index"] == e)
        out[int(e)] = (int(rows.min()), int(rows.max()) + 1)
    return out


def same(a: object, b: np.ndarray, image: bool = False) -> bool:
    x = np.asarray(a)
    if image:  # lerobot: [3, H, W] float in [0, 1]; ground truth [H, W, 3] uint8
        return x.shape == (b.shape[2], b.shape[0], b.shape[1]) and np.array_equal(
            np.rint(x * 255.0).astype(np.uint8), b.transpose(2, 0, 1)
        ) and float(np.abs(x - b.transpose(2, 0, 1) / 255.0).max()) < 1e-6
    return x.shape == b.shape and np.array_equal(x.astype(b.dtype), b)


def main(root: Path) -> int:
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    records = _Records()
    logging.getLogger().addHandler(records)
    truth = ground_truth(root)
    gt, info = truth["cols"], truth["info"]
    cams = [k for k, f in info["features"].items() if f["dtype"] == "image"]
    values = [
        "observation.state",
        "action",
        *(k for k in ("observation.depth", "observation.goal") if k in gt),
    ]
    fps = info["fps"]
    counts = {"frames": 0, "items_delta": 0, "failures": 0}
    failures: list[str] = []

    def fail(msg: str) -> None:
        counts["failures"] += 1
        if len(failures) < 20:
            failures.append(msg)

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        t0 = time.perf_counter()
        # The decoder named, or lerobot warns that torchcodec is missing (no video here anyway).
        ds = LeRobotDataset("local/jepa-shield", root=root, video_backend="pyav")
        t_open = time.perf_counter() - t0
        if len(ds) != len(gt["index"]) or ds.meta.total_episodes != len(episode_bounds(gt)):
            fail(f"length {len(ds)} frames / {ds.meta.total_episodes} episodes, parquet has "
                 f"{len(gt['index'])} / {len(episode_bounds(gt))}")
        missing = sorted(set(info["features"]) - set(ds.meta.stats or {}))
        if missing:
            fail(f"stats.json lacks {missing}")
        for task in set(gt["task"]):
            if ds.meta.get_task_index(str(task)) is None:
                fail(f"meta.get_task_index({task!r}) is None")
        # Every frame through a DataLoader: values, images, task strings.
        t0 = time.perf_counter()
        loader = torch.utils.data.DataLoader(ds, batch_size=32, shuffle=False, num_workers=0)
        for batch in loader:
            for j, i in enumerate(batch["index"].tolist()):
                counts["frames"] += 1
                for key in values:
                    if not same(batch[key][j], gt[key][i]):
                        fail(f"frame {i}: {key} differs")
                for key in cams:
                    if not same(batch[key][j], gt[key][i], image=True):
                        fail(f"frame {i}: {key} differs")
                if batch["task"][j] != gt["task"][i]:
                    fail(f"frame {i}: task {batch['task'][j]!r}, parquet {gt['task'][i]!r}")
                if ds.meta.get_task_index(batch["task"][j]) != int(gt["task_index"][i]):
                    fail(
                        f"frame {i}: get_task_index({batch['task'][j]!r}) != {gt['task_index'][i]}"
                    )
        t_iter = time.perf_counter() - t0
        # Neighbours and padding with delta_timestamps, on every item.
        deltas = {"observation.state": [-2, -1, 0, 1], "action": [0, 1, 2], cams[0]: [-1, 0]}
        delta_ts = {k: [d / fps for d in v] for k, v in deltas.items()}
        dds = LeRobotDataset(
            "local/jepa-shield", root=root, delta_timestamps=delta_ts, video_backend="pyav"
        )
        bounds = episode_bounds(gt)
        shuffled = torch.utils.data.DataLoader(dds, batch_size=16, shuffle=True, num_workers=0,
                                               generator=torch.Generator().manual_seed(0))
        for batch in shuffled:
            for j, i in enumerate(batch["index"].tolist()):
                counts["items_delta"] += 1
                lo, hi = bounds[int(gt["episode_index"][i])]
                for key, ds_ in deltas.items():
                    want_pad = np.asarray([not (lo <= i + d < hi) for d in ds_])
                    if not np.array_equal(batch[f"{key}_is_pad"][j].numpy(), want_pad):
                        fail(
                            f"item {i}: {key}_is_pad {batch[f'{key}_is_pad'][j].tolist()}, want "
                            f"{want_pad.tolist()}"
                        )
                    for n, d in enumerate(ds_):
                        k = min(max(i + d, lo), hi - 1)  # lerobot repeats the episode's edge frame
                        if not same(batch[key][j][n], gt[key][k], image=key in cams):
                            fail(f"item {i}: {key} at delta {d} is not frame {k}")
    warned = [f"{w.category.__name__}: {w.message}" for w in caught] + records.records
    print(
        f"lerobot opened {root} in {t_open:.2f} s: {len(ds)} frames, {ds.meta.total_episodes} "
        "episodes, "
        f"cameras {cams}, features {len(info['features'])}"
    )
    print(
        f"checked {counts['frames']} frames ({', '.join(values + cams)}, task) in {t_iter:.2f} s "
        "and "
        f"{counts['items_delta']} delta_timestamps items {deltas}"
    )
    print(f"mismatches: {counts['failures']}; warnings: {len(warned)}")
    for msg in failures + warned[:20]:
        print("  " + msg)
    ok = (
        counts["failures"] == 0
        and not warned
        and counts["frames"] == len(gt["index"]) == counts["items_delta"]
    )
    print("lerobot compatibility: " + ("PASS" if ok else "FAIL"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
