"""LeRobot v3.0 on-disk layout, written and read with pyarrow, committed crash-safely.

Layout under the dataset root (lerobot 0.4's `LeRobotDataset` reads it; docs/lerobot.md)::

    meta/info.json                              codebase_version "v3.0", fps, features, templates
    meta/tasks.parquet                          task_index, indexed (pandas) by the task string
    meta/stats.json                             per-feature min/max/mean/std/count/q01..q99
    meta/episodes/chunk-XXX/file-XXX.parquet    one row per episode: offsets, length, labels, seed
    data/chunk-XXX/file-XXX.parquet             one row per control step, many episodes per file
    candidates/chunk-XXX/file-XXX.parquet       one row per (set, candidate) with realised outcome

Camera frames are lerobot `image` features: a {bytes, path} struct holding a lossless PNG, which
lerobot decodes to [3, H, W] float in [0, 1]. Depth is a declared [H, W] float32 array in metres,
clipped to the declared `max_m` (the simulator's far plane lies ~100 m away; beyond `max_m` is
background). `label.*` columns and `candidates/` are jepa-shield's own; lerobot carries them.

Episodes are committed in `episode_index` order, 0, 1, 2, ...: lerobot finds episode e at row e
of the concatenated `meta/episodes` files and frame i at row i of the concatenated data files.

Crash safety. A commit (one or more finished episodes) writes its data file, then its candidate
file, each to a temporary name, fsyncs it and renames it into place (`os.replace` is atomic), and
only then writes the episode-index file `meta/episodes/.../file-N.parquet` the same way. The
episode-index files are the source of truth: an episode exists if and only if an index row names
it, so a process killed at any instant leaves either the whole commit or none of it. Data or
candidate files that no index row names (and `*.tmp` files) are orphans: our reader never opens
them and a resuming writer deletes them (lerobot would read an orphaned data file: resume a
killed collection before opening it there). `info.json` totals and `stats.json` are derived from
the index and rewritten after each commit; the reader recomputes totals from the index.
"""

from __future__ import annotations

import io
import json
import logging
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from jepa_shield.data.episode import CandidateSets, DatasetError, Episode
from jepa_shield.types import ACTION_DIM, CHANNELS

log = logging.getLogger(__name__)

CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
CANDIDATES_PATH = "candidates/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
_FILE_RE = re.compile(r"chunk-(\d+)/file-(\d+)\.parquet$")
IMAGE_TYPE = pa.struct([("bytes", pa.binary()), ("path", pa.string())])  # datasets.Image()
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)  # lerobot's q01 .. q99


# --------------------------------------------------------------------------------------------
# Small filesystem helpers: every file lands by an atomic rename of a durable temporary.
# --------------------------------------------------------------------------------------------
def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _atomic_write(path: Path, write: Any) -> None:
    """Write through `write(tmp_path)`, fsync, then rename over `path` and fsync the folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    write(tmp)
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _read_table(path: Path, columns: Sequence[str] | None = None) -> pa.Table:
    # ParquetFile rather than pq.read_table: the latter imports pyarrow.dataset (seconds).
    with pq.ParquetFile(path) as f:
        return f.read(columns=list(columns) if columns is not None else None)


def _write_table(path: Path, table: pa.Table) -> None:
    _atomic_write(path, lambda tmp: pq.write_table(table, tmp, compression="zstd"))


def _write_json(path: Path, obj: dict[str, Any]) -> None:
    def write(tmp: Path) -> None:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=False) + "\n")

    _atomic_write(path, write)


def _template(template: str, file_index: int, chunks_size: int) -> str:
    return template.format(chunk_index=file_index // chunks_size, file_index=file_index)


# --------------------------------------------------------------------------------------------
# Columns: NumPy arrays <-> Arrow, by lerobot feature type.
# --------------------------------------------------------------------------------------------
def encode_png(frames: np.ndarray) -> pa.StructArray:
    """[T, H, W, 3] uint8 -> a datasets.Image column of lossless PNGs."""
    from PIL import Image

    blobs = []
    for frame in frames:
        buf = io.BytesIO()
        Image.fromarray(np.ascontiguousarray(frame)).save(buf, format="PNG", compress_level=1)
        blobs.append(buf.getvalue())
    return pa.StructArray.from_arrays(
        [pa.array(blobs, pa.binary()), pa.nulls(len(blobs), pa.string())], fields=list(IMAGE_TYPE)
    )


def decode_png(column: pa.Array | pa.ChunkedArray) -> np.ndarray:
    """A datasets.Image column -> [T, H, W, 3] uint8."""
    from PIL import Image

    blobs = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    frames = [
        np.asarray(Image.open(io.BytesIO(b)).convert("RGB"))
        for b in blobs.field("bytes").to_pylist()
    ]
    return np.stack(frames) if frames else np.zeros((0, 0, 0, 3), np.uint8)


def _nested(values: np.ndarray) -> pa.Array:
    """[T, *shape] -> a column of nested fixed-size lists ([T, H, W] -> list of H lists of W)."""
    arr: pa.Array = pa.array(np.ascontiguousarray(values).ravel())
    for size in reversed(values.shape[1:]):
        arr = pa.FixedSizeListArray.from_arrays(arr, int(size))
    return arr


def _to_arrow(values: np.ndarray, feature: dict[str, Any]) -> pa.Array:
    if feature["dtype"] == "image":
        return encode_png(values)
    if list(feature["shape"]) == [1]:
        return pa.array(values.reshape(-1))
    return _nested(values)


def column_array(column: pa.ChunkedArray | pa.Array, feature: dict[str, Any]) -> np.ndarray:
    """A column back to [T, *shape] (images [T, H, W, 3] uint8), for flat or nested lists."""
    if feature["dtype"] == "image":
        return decode_png(column)
    col = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    n = len(col)
    while (
        pa.types.is_list(col.type)
        or pa.types.is_fixed_size_list(col.type)
        or pa.types.is_large_list(col.type)
    ):
        col = col.flatten()
    values = col.to_numpy(zero_copy_only=False)
    shape = [] if list(feature["shape"]) == [1] else list(feature["shape"])
    return values.astype(feature["dtype"]).reshape(n, *shape)  # a writable copy


# --------------------------------------------------------------------------------------------
# Features (info.json) and statistics.
# --------------------------------------------------------------------------------------------
def _scalar(dtype: str) -> dict[str, Any]:
    return {"dtype": dtype, "shape": [1], "names": None}


def episode_features(ep: Episode, depth_max_m: float | None = None) -> dict[str, dict[str, Any]]:
    """LeRobot feature entries (dtype, shape, names) describing one episode's columns."""
    feats: dict[str, dict[str, Any]] = {
        "observation.state": {"dtype": "float32", "shape": [int(ep.state.shape[1])], "names": None},
    }
    if ep.goal is not None:
        feats["observation.goal"] = {
            "dtype": "float32",
            "shape": [int(ep.goal.shape[1])],
            "names": None,
        }
    for cam in sorted(ep.images):
        h, w, c = (int(x) for x in ep.images[cam].shape[1:])
        feats[f"observation.images.{cam}"] = {
            "dtype": "image", "shape": [h, w, c], "names": ["height", "width", "channels"],
        }  # fmt: skip
    if ep.depth is not None:
        h, w = (int(x) for x in ep.depth.shape[1:])
        info: dict[str, Any] = {"unit": "m", "min_m": 0.0}
        if depth_max_m is not None:
            info.update(max_m=float(depth_max_m), beyond_max="clipped to max_m (background)")
        feats["observation.depth"] = {
            "dtype": "float32", "shape": [h, w], "names": ["height", "width"], "info": info,
        }  # fmt: skip
    feats["action"] = {"dtype": "float32", "shape": [ACTION_DIM], "names": list(CHANNELS)}
    for name, dtype in (
        ("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"),
        ("index", "int64"), ("task_index", "int64"), ("next.done", "bool"),
        ("label.collision", "bool"), ("label.progress", "float32"), ("label.stuck", "bool"),
        ("label.success", "bool"), ("label.failure", "bool"),
    ):  # fmt: skip
        feats[name] = _scalar(dtype)
    return feats


def episode_columns(ep: Episode, first_index: int, task_index: int, fps: float,
                    depth_max_m: float | None = None) -> dict[str, np.ndarray]:
    """Every feature of one episode as a [T, *shape] array (the rows of its data file)."""
    t = ep.length
    frame = np.arange(t, dtype=np.int64)
    cols: dict[str, np.ndarray] = {"observation.state": ep.state.astype(np.float32)}
    if ep.goal is not None:
        cols["observation.goal"] = ep.goal.astype(np.float32)
    for cam in sorted(ep.images):
        cols[f"observation.images.{cam}"] = ep.images[cam]
    if ep.depth is not None:
        hi = np.inf if depth_max_m is None else depth_max_m
        cols["observation.depth"] = np.clip(ep.depth, 0.0, hi).astype(np.float32)
    cols.update({
        "action": ep.action.astype(np.float32),
        "timestamp": (frame / fps).astype(np.float32),
        "frame_index": frame,
        "episode_index": np.full(t, ep.episode_index, np.int64),
        "index": np.arange(first_index, first_index + t, dtype=np.int64),
        "task_index": np.full(t, task_index, np.int64),
        "next.done": frame == t - 1,
        "label.collision": ep.collision.astype(bool),
        "label.progress": ep.progress.astype(np.float32),
        "label.stuck": ep.stuck.astype(bool),
        "label.success": ep.success.astype(bool),
        "label.failure": np.full(t, ep.failure),
    })  # fmt: skip
    return cols


def feature_stats(values: np.ndarray, feature: dict[str, Any]) -> dict[str, list[float]]:
    """One episode's statistics of one feature, as lerobot computes them (count: frames).

    Vectors per component, scalars [1]; images per channel in [0, 1]; other arrays (depth)
    pooled over their pixels ([1], broadcastable to the feature's shape).
    """
    x = values.astype(np.float64)
    if feature["dtype"] in ("image", "video"):
        x = x.reshape(-1, x.shape[-1]) / 255.0  # [T*H*W, 3]
    elif len(feature["shape"]) > 1:
        x = x.reshape(-1, 1)
    else:
        x = x.reshape(x.shape[0], -1)  # [T, d]
    out = {
        "min": x.min(axis=0).tolist(), "max": x.max(axis=0).tolist(),
        "mean": x.mean(axis=0).tolist(), "std": x.std(axis=0).tolist(),
        "count": [float(values.shape[0])],
    }  # fmt: skip
    for q, v in zip(QUANTILES, np.quantile(x, QUANTILES, axis=0), strict=True):
        out[f"q{round(q * 100):02d}"] = v.tolist()
    return out


def aggregate_stats(per_episode: Iterable[dict[str, dict[str, list[float]]]],
                    features: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Pooled statistics over episodes: exact pooled mean and variance, min of mins, max of
    maxes, quantiles the count-weighted mean of the episodes' (lerobot's aggregation)."""
    acc: dict[str, dict[str, np.ndarray]] = {}
    for stats in per_episode:
        for name, s in stats.items():
            n = float(s["count"][0])
            mean, std = np.asarray(s["mean"]), np.asarray(s["std"])
            a = acc.setdefault(name, {
                "n": np.zeros(1), "sum": np.zeros_like(mean), "sq": np.zeros_like(mean),
                "min": np.full_like(mean, np.inf), "max": np.full_like(mean, -np.inf),
            })  # fmt: skip
            a["n"] += n
            a["sum"] += n * mean
            a["sq"] += n * (std**2 + mean**2)
            a["min"] = np.minimum(a["min"], s["min"])
            a["max"] = np.maximum(a["max"], s["max"])
            for key in (k for k in s if k[0] == "q" and k[1:].isdigit()):
                a[key] = a.get(key, np.zeros_like(mean)) + n * np.asarray(s[key])
    out: dict[str, Any] = {}
    for name, a in acc.items():
        n = float(a["n"][0])
        mean = a["sum"] / n
        var = np.maximum(a["sq"] / n - mean**2, 0.0)
        shape = [-1, 1, 1] if features[name]["dtype"] in ("image", "video") else [-1]
        entry = {"min": a["min"], "max": a["max"], "mean": mean, "std": np.sqrt(var)}
        entry.update({k: v / n for k, v in a.items() if k[0] == "q"})
        out[name] = {k: v.reshape(shape).tolist() for k, v in entry.items()}
        out[name]["count"] = [int(n)]
    return out


# --------------------------------------------------------------------------------------------
# Tables.
# --------------------------------------------------------------------------------------------
def _data_table(
    columns: Sequence[dict[str, np.ndarray]], features: dict[str, dict[str, Any]]
) -> pa.Table:
    """The data file of one commit: every episode's columns, in feature order."""
    for cols in columns:
        if cols.keys() != features.keys():
            raise DatasetError("episodes in one commit must have the same optional features")
    return pa.table({
        name: pa.concat_arrays([_to_arrow(c[name], feat) for c in columns])
        for name, feat in features.items()
    })  # fmt: skip


def _candidate_table(episodes: Sequence[Episode]) -> pa.Table | None:
    parts = []
    for ep in episodes:
        c = ep.candidates
        if c is None or c.n_sets == 0:
            continue
        m, k, h, a = c.actions.shape
        flat = c.actions.reshape(m * k, h * a).astype(np.float32)  # [M*K, H*A]
        parts.append(pa.table({
            "episode_index": pa.array(np.full(m * k, ep.episode_index, np.int64)),
            "frame_index": pa.array(np.repeat(c.frame_index, k).astype(np.int64)),
            "cand_index": pa.array(np.tile(np.arange(k, dtype=np.int64), m)),
            "horizon": pa.array(np.full(m * k, h, np.int64)),
            "actions": _nested(flat),
            "collision": pa.array(c.collision.reshape(-1)),
            "progress": pa.array(c.progress.reshape(-1).astype(np.float32)),
            "success": pa.array(c.success.reshape(-1)),
            "stuck": pa.array(c.stuck.reshape(-1)),
            "steps": pa.array(c.steps.reshape(-1).astype(np.int64)),
        }))  # fmt: skip
    if not parts:
        return None
    try:
        return pa.concat_tables(parts)
    except pa.ArrowInvalid as err:
        raise DatasetError("candidate sets in one commit must share K and H") from err


def _candidates_from_table(table: pa.Table) -> CandidateSets:
    """Rows of one episode's candidate table (sorted by frame, candidate) -> CandidateSets."""
    order = np.lexsort(
        (table.column("cand_index").to_numpy(), table.column("frame_index").to_numpy())
    )
    table = table.take(pa.array(order))
    frames = table.column("frame_index").to_numpy()
    set_frames = np.unique(frames)
    m = len(set_frames)
    k = len(frames) // max(m, 1)
    h = int(table.column("horizon")[0].as_py())
    if m * k != len(frames):
        raise DatasetError("candidate table: sets of unequal size")

    def grid(name: str, dtype: Any) -> np.ndarray:
        return table.column(name).to_numpy(zero_copy_only=False).astype(dtype).reshape(m, k)

    return CandidateSets(
        frame_index=set_frames.astype(np.int64),
        actions=column_array(table.column("actions"), {"dtype": "float32", "shape": [h, ACTION_DIM]}
                             ).reshape(m, k, h, ACTION_DIM),
        collision=grid("collision", bool), progress=grid("progress", np.float32),
        success=grid("success", bool), stuck=grid("stuck", bool), steps=grid("steps", np.int64),
    )  # fmt: skip


# --------------------------------------------------------------------------------------------
# Writer.
# --------------------------------------------------------------------------------------------
@dataclass
class DatasetInfo:
    """What a new dataset is created with; `extra` lands in info.json under "jepa_shield"."""

    fps: float
    robot_type: str
    tasks: tuple[str, ...]
    chunks_size: int = 1000
    depth_max_m: float | None = None  # depth is clipped to [0, depth_max_m] and declared so
    extra: dict[str, Any] = field(default_factory=dict)


def write_tasks(path: Path, tasks: Sequence[str]) -> None:
    """meta/tasks.parquet as lerobot reads it: a pandas frame of task_index indexed by task."""
    import pandas as pd

    frame = pd.DataFrame({"task_index": np.arange(len(tasks), dtype=np.int64)},
                         index=pd.Index(list(tasks), name="task"))  # fmt: skip
    _write_table(path, pa.Table.from_pandas(frame))


def read_tasks(path: Path) -> dict[int, str]:
    """task_index -> task of a tasks.parquet (the task string is a column or the pandas index)."""
    table = _read_table(path)
    text = (pa.types.is_string, pa.types.is_large_string)
    names = [
        f.name for f in table.schema if f.name != "task_index" and any(t(f.type) for t in text)
    ]
    if "task_index" not in table.column_names or not names:
        raise DatasetError(f"{path}: expected a task_index column and a task string column")
    key = "task" if "task" in names else names[0]
    idx = table.column("task_index").to_pylist()
    return {int(i): str(t) for i, t in zip(idx, table.column(key).to_pylist(), strict=True)}


def _read_index_files(root: Path) -> list[tuple[int, pa.Table]]:
    files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    out = []
    for path in files:
        match = _FILE_RE.search(path.as_posix())
        if match is None:
            continue
        out.append((int(match.group(2)), _read_table(path)))
    return out


def _stats_from_row(row: dict[str, Any]) -> dict[str, dict[str, list[float]]]:
    stats: dict[str, dict[str, list[float]]] = {}
    for key, value in row.items():
        if key.startswith("stats/"):
            _, feat, stat = key.split("/")
            stats.setdefault(feat, {})[stat] = list(value)
    return stats


class DatasetWriter:
    """Appends committed episodes to a dataset; see the module docstring for the protocol.

    Only one writer may own a dataset at a time (the collector's main process).
    """

    def __init__(
        self, root: str | Path, info: DatasetInfo | None = None, resume: bool = False
    ) -> None:
        self.root = Path(root)
        info_path = self.root / "meta" / "info.json"
        if info_path.exists():
            if not resume:
                raise DatasetError(
                    f"{self.root}: a dataset already exists there (resume it or pick a new folder)"
                )
            self.info = json.loads(info_path.read_text())
            self._load_index()
            if [int(r["episode_index"]) for r in self._rows] != list(range(len(self._rows))):
                raise DatasetError(f"{self.root}: its episodes are not committed in order 0, 1, "
                                   "2, ...; lerobot cannot read it, collect into a new "
                                   "folder")  # fmt: skip
            self._remove_orphans()
            self._write_derived()  # the last run may have died between its commit and these
        else:
            if info is None:
                raise DatasetError(
                    f"{self.root}: no dataset to resume and no DatasetInfo to create one"
                )
            self._create(info)

    # -- creation and resume ------------------------------------------------------------------
    def _create(self, info: DatasetInfo) -> None:
        (self.root / "meta").mkdir(parents=True, exist_ok=True)
        self.info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": info.robot_type,
            "total_episodes": 0,
            "total_frames": 0,
            "total_tasks": len(info.tasks),
            "chunks_size": info.chunks_size,
            "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 200,
            "fps": int(info.fps) if float(info.fps).is_integer() else info.fps,
            "splits": {},
            "data_path": DATA_PATH,
            "video_path": None,
            "candidates_path": CANDIDATES_PATH,
            "features": {},
            "jepa_shield": {**info.extra, "depth_max_m": info.depth_max_m},
        }
        write_tasks(self.root / "meta" / "tasks.parquet", info.tasks)
        self._rows: list[dict[str, Any]] = []
        self._next_file = 0
        _write_json(self.root / "meta" / "info.json", self.info)

    def _load_index(self) -> None:
        self._rows = []
        max_file = -1
        for file_index, table in _read_index_files(self.root):
            self._rows.extend(table.to_pylist())
            max_file = max(max_file, file_index)
        self._next_file = max_file + 1

    def _remove_orphans(self) -> None:
        """Delete temporaries and data/candidate files that no committed index row names."""
        size = int(self.info["chunks_size"])
        named = {_template(DATA_PATH, r["data/file_index"], size) for r in self._rows}
        named |= {_template(CANDIDATES_PATH, r["candidates/file_index"], size)
                  for r in self._rows if r["candidates/file_index"] >= 0}  # fmt: skip
        for sub in ("data", "candidates", "meta/episodes"):
            for path in (self.root / sub).glob("chunk-*/*"):
                rel = path.relative_to(self.root).as_posix()
                orphan = path.name.endswith(".tmp") or (sub != "meta/episodes" and rel not in named)
                if orphan:
                    log.info("removing orphaned %s", rel)
                    path.unlink()

    @property
    def tasks(self) -> list[str]:
        by_index = read_tasks(self.root / "meta" / "tasks.parquet")
        return [by_index[i] for i in sorted(by_index)]

    @property
    def index_rows(self) -> list[dict[str, Any]]:
        """The committed episode-index rows (success, collided, candidates/n_mixed, ...)."""
        return list(self._rows)

    @property
    def committed(self) -> set[int]:
        return {int(r["episode_index"]) for r in self._rows}

    @property
    def total_frames(self) -> int:
        return sum(int(r["length"]) for r in self._rows)

    # -- commit -------------------------------------------------------------------------------
    def commit(self, episodes: Sequence[Episode]) -> None:
        """Atomically add finished episodes: after return they are durable, before it absent.

        They must continue the committed episodes in order (0, 1, 2, ...): lerobot finds an
        episode by its row in meta/episodes.
        """
        if not episodes:
            return
        task_index = {t: i for i, t in enumerate(self.tasks)}
        seen = self.committed
        for expected, ep in enumerate(episodes, start=len(self._rows)):
            ep.validate()
            if ep.episode_index in seen:
                raise DatasetError(f"episode {ep.episode_index} is already in {self.root}")
            if ep.episode_index != expected:
                raise DatasetError(
                    f"episode {ep.episode_index} committed out of order: the next is {expected}"
                )
            if ep.task not in task_index:
                raise DatasetError(f"episode {ep.episode_index}: unknown task {ep.task!r}")
            seen.add(ep.episode_index)
        self._check_features(episodes)
        size, file_index = int(self.info["chunks_size"]), self._next_file
        fps, depth_max = self.info["fps"], self.info["jepa_shield"].get("depth_max_m")
        columns, start = [], self.total_frames
        for ep in episodes:
            columns.append(episode_columns(ep, start, task_index[ep.task], fps, depth_max))
            start += ep.length
        _write_table(
            self.root / _template(DATA_PATH, file_index, size),
            _data_table(columns, self.info["features"]),
        )
        cand = _candidate_table(episodes)
        if cand is not None:
            _write_table(self.root / _template(CANDIDATES_PATH, file_index, size), cand)
        rows = self._index_rows(episodes, columns, file_index, with_candidates=cand is not None)
        # The commit point: from here on these episodes exist.
        _write_table(
            self.root / _template(EPISODES_PATH, file_index, size), pa.Table.from_pylist(rows)
        )
        self._rows.extend(rows)
        self._next_file += 1
        self._write_derived()

    def _check_features(self, episodes: Sequence[Episode]) -> None:
        for ep in episodes:
            feats = episode_features(ep, self.info["jepa_shield"].get("depth_max_m"))
            if not self.info["features"]:
                self.info["features"] = feats
                _write_json(self.root / "meta" / "info.json", self.info)
            elif feats != self.info["features"]:
                have = self.info["features"]
                diff = sorted(k for k in set(feats) | set(have) if feats.get(k) != have.get(k))
                raise DatasetError(
                    f"episode {ep.episode_index}: features {diff} differ from the dataset's"
                )

    def _index_rows(self, episodes: Sequence[Episode], columns: Sequence[dict[str, np.ndarray]],
                    file_index: int, with_candidates: bool) -> list[dict[str, Any]]:
        rows, row, feats = [], 0, self.info["features"]
        for ep, cols in zip(episodes, columns, strict=True):
            start = int(cols["index"][0])
            c = ep.candidates
            has_sets = c is not None and c.n_sets > 0
            r: dict[str, Any] = {
                "episode_index": ep.episode_index,
                "tasks": [ep.task],
                "task_index": int(cols["task_index"][0]),
                "length": ep.length,
                "data/chunk_index": file_index // int(self.info["chunks_size"]),
                "data/file_index": file_index,
                "data/from_row": row,
                "data/to_row": row + ep.length,
                "dataset_from_index": start,
                "dataset_to_index": start + ep.length,
                "meta/episodes/chunk_index": file_index // int(self.info["chunks_size"]),
                "meta/episodes/file_index": file_index,
                "candidates/file_index": file_index if with_candidates else -1,
                "candidates/n_sets": c.n_sets if c is not None else 0,
                "candidates/n_mixed": int(c.mixed().sum()) if has_sets and c is not None else 0,
                "candidates/n_mixed_collision": int(c.mixed(True).sum())
                if has_sets and c is not None
                else 0,
                "success": ep.succeeded,
                "failure": ep.failure,
                "collided": bool(ep.collision.any()),
                "stuck": bool(ep.stuck.any()),
                "final_progress": float(ep.progress[-1]),
                "seed": int(ep.seed),
                "config": json.dumps(ep.config, sort_keys=True),
            }
            for name, values in cols.items():
                for stat, value in feature_stats(values, feats[name]).items():
                    r[f"stats/{name}/{stat}"] = value
            rows.append(r)
            row += ep.length
        return rows

    def _write_derived(self) -> None:
        """Rewrite info.json totals, the decision-relevance summary and stats.json from the
        index."""
        self.info["total_episodes"] = len(self._rows)
        self.info["total_frames"] = self.total_frames
        self.info["splits"] = {"all": f"0:{len(self._rows)}"}
        self.info["jepa_shield"]["decision_relevance"] = decision_relevance(self._rows)
        _write_json(self.root / "meta" / "info.json", self.info)
        stats = aggregate_stats((_stats_from_row(r) for r in self._rows), self.info["features"])
        _write_json(self.root / "meta" / "stats.json", stats)


def decision_relevance(rows: Sequence[dict[str, Any]]) -> dict[str, float | int]:
    """Fraction of candidate-set steps whose set is mixed (some candidates bad, some not)."""
    n = sum(int(r["candidates/n_sets"]) for r in rows)
    mixed = sum(int(r["candidates/n_mixed"]) for r in rows)
    mixed_c = sum(int(r["candidates/n_mixed_collision"]) for r in rows)
    return {
        "n_sets": n,
        "fraction_mixed": mixed / n if n else float("nan"),
        "fraction_mixed_collision": mixed_c / n if n else float("nan"),
    }


# --------------------------------------------------------------------------------------------
# Reader.
# --------------------------------------------------------------------------------------------
class EpisodeTable:
    """What every dataset reader exposes from its info and episode index rows."""

    info: dict[str, Any]
    _rows: dict[int, dict[str, Any]]

    @property
    def episode_indices(self) -> list[int]:
        return sorted(self._rows)

    def __len__(self) -> int:
        return len(self._rows)

    @property
    def fps(self) -> float:
        return float(self.info["fps"])

    @property
    def features(self) -> dict[str, Any]:
        return dict(self.info["features"])


class DatasetReader(EpisodeTable):
    """Read access to the committed episodes of a dataset (orphaned files are never opened)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        info_path = self.root / "meta" / "info.json"
        if not info_path.exists():
            raise DatasetError(f"{self.root}: no meta/info.json, not a dataset")
        self.info: dict[str, Any] = json.loads(info_path.read_text())
        if self.info.get("codebase_version") != CODEBASE_VERSION:
            raise DatasetError(
                f"{self.root}: codebase_version {self.info.get('codebase_version')!r}, expected "
                f"{CODEBASE_VERSION}"
            )
        self.tasks: dict[int, str] = read_tasks(self.root / "meta" / "tasks.parquet")
        self._rows: dict[int, dict[str, Any]] = {}
        for _, table in _read_index_files(self.root):
            for r in table.to_pylist():
                e = int(r["episode_index"])
                if e in self._rows:
                    raise DatasetError(f"{self.root}: episode {e} is committed twice")
                self._rows[e] = r
        self._cache: tuple[tuple[str, tuple[str, ...]], pa.Table] | None = None

    @property
    def total_frames(self) -> int:
        return sum(int(r["length"]) for r in self._rows.values())

    def meta(self, episode: int) -> dict[str, Any]:
        """The episode-index row: length, offsets, success, failure, seed, config (JSON), stats."""
        try:
            return dict(self._rows[episode])
        except KeyError:
            raise DatasetError(f"{self.root}: no committed episode {episode}") from None

    def stats(self) -> dict[str, Any]:
        """Pooled feature statistics over the committed episodes (recomputed from the index)."""
        return aggregate_stats((_stats_from_row(r) for r in self._rows.values()), self.features)

    def decision_relevance(self) -> dict[str, float | int]:
        return decision_relevance(list(self._rows.values()))

    def _table(self, rel: str, columns: tuple[str, ...]) -> pa.Table:
        key = (rel, columns)
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        path = self.root / rel
        if not path.exists():
            raise DatasetError(f"{self.root}: committed file {rel} is missing")
        table = _read_table(path, columns)
        self._cache = (key, table)
        return table

    def load_episode(self, episode: int, images: bool = True, candidates: bool = True,
                     depth: bool = True) -> Episode:
        """One committed episode; `images`/`depth`/`candidates` False skip reading those."""
        r = self.meta(episode)
        size = int(self.info["chunks_size"])
        feats = self.info["features"]
        skip = {k for k in feats if (not images and k.startswith("observation.images."))}
        if not (images and depth):
            skip.add("observation.depth")
        columns = tuple(k for k in feats if k not in skip)
        table = self._table(_template(DATA_PATH, r["data/file_index"], size), columns)
        table = table.slice(r["data/from_row"], r["length"])
        if table.column("episode_index")[0].as_py() != episode:
            raise DatasetError(
                f"{self.root}: index row of episode {episode} points at the wrong rows"
            )

        def arr(name: str, dtype: Any) -> np.ndarray:
            return column_array(table.column(name), feats[name]).astype(dtype, copy=False)

        def col(name: str, dtype: Any) -> np.ndarray:
            return table.column(name).to_numpy(zero_copy_only=False).astype(dtype)

        cams = [
            k.removeprefix("observation.images.")
            for k in feats
            if k.startswith("observation.images.")
        ]
        return Episode(
            episode_index=episode,
            task=self.tasks[int(r["task_index"])],
            seed=int(r["seed"]),
            state=arr("observation.state", np.float32),
            action=arr("action", np.float32),
            collision=col("label.collision", bool),
            progress=col("label.progress", np.float32),
            stuck=col("label.stuck", bool),
            success=col("label.success", bool),
            images={c: arr(f"observation.images.{c}", np.uint8) for c in cams} if images else {},
            depth=arr("observation.depth", np.float32) if "observation.depth" in columns else None,
            goal=arr("observation.goal", np.float32) if "observation.goal" in feats else None,
            candidates=self.load_candidates(episode) if candidates else None,
            config=json.loads(r["config"]),
        )

    def load_candidates(self, episode: int) -> CandidateSets | None:
        """The episode's candidate sets, or None if none were recorded."""
        r = self.meta(episode)
        if int(r["candidates/file_index"]) < 0 or int(r["candidates/n_sets"]) == 0:
            return None
        path = self.root / _template(
            CANDIDATES_PATH, r["candidates/file_index"], int(self.info["chunks_size"])
        )
        if not path.exists():
            raise DatasetError(f"{self.root}: committed candidate file {path.name} is missing")
        table = _read_table(path)
        mask = np.asarray(table.column("episode_index").to_numpy() == episode)
        return _candidates_from_table(table.filter(pa.array(mask)))
