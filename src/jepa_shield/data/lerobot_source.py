"""Standard LeRobot v3.0 datasets that jepa-shield did not write, read as `Episode`s.

The dataset's own layout is followed (lerobot 0.4's `LeRobotDatasetMetadata`): episodes in
meta/episodes rows, frames in the data files at rows dataset_from_index..dataset_to_index, camera
streams as `video` features (mp4 per camera and file, decoded with PyAV, `data/video.py`) or
`image` features (PNG/JPEG in the parquet). A `RobotMapping` (`data/mapping.py`) turns the
robot's state and action into the shared layouts and says where labels come from; a label that
no source gives is listed in `Episode.unlabelled`, and the heads it would train stay untrained.

`open_dataset(root, mapping)` picks this reader for datasets without jepa-shield's own
metadata and `DatasetReader` for the rest.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from jepa_shield.data.episode import DatasetError, Episode
from jepa_shield.data.lerobot import (
    CODEBASE_VERSION,
    DatasetReader,
    EpisodeTable,
    _read_index_files,
    _read_table,
    column_array,
    read_tasks,
)
from jepa_shield.data.mapping import LABELS, RobotMapping, shared_actions, shared_state
from jepa_shield.data.video import decode_video, frames_at


def is_jepa_shield(root: str | Path) -> bool:
    info = Path(root) / "meta" / "info.json"
    return info.exists() and "jepa_shield" in json.loads(info.read_text())


def open_dataset(root: str | Path, mapping: str | Path | RobotMapping | None = None) -> Any:
    """A reader of `root`: `DatasetReader` for jepa-shield's datasets, else `LeRobotSource`."""
    if is_jepa_shield(root):
        return DatasetReader(root)
    if mapping is None:
        raise DatasetError(f"{root}: a LeRobot dataset not written by jepa-shield needs a robot "
                           "mapping file (--mapping FILE; docs/lerobot.md)")  # fmt: skip
    return LeRobotSource(
        root, mapping if isinstance(mapping, RobotMapping) else RobotMapping.load(mapping)
    )


class LeRobotSource(EpisodeTable):
    """Episodes of a LeRobot v3.0 dataset in the shared layouts (the reader `WindowDataset` uses).

    `features` lists the one mapped camera as "observation.images.<name>" (the key without its
    "observation.images." prefix), the 18-d shared state and the shared action;
    `info["robot_type"]` is the mapping's embodiment.
    """

    def __init__(self, root: str | Path, mapping: RobotMapping) -> None:
        from jepa_shield.embodiment import load_embodiment

        self.root, self.mapping = Path(root), mapping
        info_path = self.root / "meta" / "info.json"
        if not info_path.exists():
            raise DatasetError(f"{self.root}: no meta/info.json, not a LeRobot dataset")
        self.source_info: dict[str, Any] = json.loads(info_path.read_text())
        if self.source_info.get("codebase_version") != CODEBASE_VERSION:
            raise DatasetError(
                f"{self.root}: codebase_version {self.source_info.get('codebase_version')!r}, "
                f"expected {CODEBASE_VERSION} (convert it with lerobot first)"
            )
        self.emb = load_embodiment(mapping.embodiment)
        feats = self.source_info["features"]
        cams = [k for k, f in feats.items() if f["dtype"] in ("video", "image")]
        key = mapping.camera or (cams[0] if cams else None)
        if key is None or key not in cams:
            raise DatasetError(
                f"{self.root}: camera {key!r} is not an image or video feature ({cams})"
            )
        self.camera_key: str = key
        for key in (mapping.state.key, mapping.action.key):
            if key not in feats:
                raise DatasetError(
                    f"{self.root}: mapping names {key!r}, the dataset has {sorted(feats)}"
                )
        self.camera = self.camera_key.removeprefix("observation.images.")
        self.tasks = read_tasks(self.root / "meta" / "tasks.parquet")
        self._rows = {
            int(r["episode_index"]): r
            for _, t in _read_index_files(self.root)
            for r in t.to_pylist()
        }
        self._files: dict[str, pa.Table | tuple[np.ndarray, np.ndarray]] = {}
        h, w, c = feats[self.camera_key]["shape"]
        if feats[self.camera_key].get("names") and feats[self.camera_key]["names"][0] in (
            "channels",
            "channel",
        ):
            c, h, w = feats[self.camera_key]["shape"]
        self.info: dict[str, Any] = {
            "robot_type": mapping.embodiment,
            "fps": self.source_info["fps"],
            "features": {
                "observation.state": {"dtype": "float32", "shape": [18], "names": None},
                f"observation.images.{self.camera}": {
                    "dtype": "image",
                    "shape": [h, w, c],
                    "names": None,
                },
                "action": {"dtype": "float32", "shape": [10], "names": None},
            },
            "source": {"robot_type": self.source_info.get("robot_type"), "camera": self.camera_key},
        }

    def meta(self, episode: int) -> dict[str, Any]:
        try:
            return dict(self._rows[episode])
        except KeyError:
            raise DatasetError(f"{self.root}: no episode {episode}") from None

    def unlabelled(self) -> tuple[str, ...]:
        """Labels this dataset has no source for at all (the mapping's "none" without a
        function)."""
        lab = self.mapping.labels
        if lab.function is not None:
            return ()
        none = {n for n in LABELS if getattr(lab, n) == "none"}
        if "success" in none and lab.progress == "from_success":
            none.add("progress")
        return tuple(n for n in LABELS if n in none)

    # -- files ---------------------------------------------------------------------------------
    def _cached(self, rel: str, load: Any) -> Any:
        if rel not in self._files:
            if len(self._files) > 8:  # a few files at a time: datasets are read episode by episode
                self._files.pop(next(iter(self._files)))
            path = self.root / rel
            if not path.exists():
                raise DatasetError(f"{self.root}: {rel} is missing")
            self._files[rel] = load(path)
        return self._files[rel]

    def _frames(self, r: dict[str, Any]) -> pa.Table:
        rel = self.source_info["data_path"].format(
            chunk_index=r["data/chunk_index"], file_index=r["data/file_index"]
        )
        table = self._cached(rel, _read_table)
        ep = table.column("episode_index").to_numpy()
        rows = np.flatnonzero(ep == int(r["episode_index"]))
        if len(rows) != int(r["length"]):
            raise DatasetError(
                f"{self.root}: episode {r['episode_index']} has {len(rows)} rows in {rel}, "
                f"meta/episodes says {r['length']}"
            )
        table = table.take(pa.array(rows))
        return table.take(
            pa.array(np.argsort(table.column("frame_index").to_numpy(), kind="stable"))
        )

    def _images(self, r: dict[str, Any], table: pa.Table) -> np.ndarray:
        feat = self.source_info["features"][self.camera_key]
        if feat["dtype"] == "image":
            return column_array(table.column(self.camera_key), feat)
        key = self.camera_key
        rel = self.source_info["video_path"].format(
            video_key=key,
            chunk_index=r[f"videos/{key}/chunk_index"],
            file_index=r[f"videos/{key}/file_index"],
        )
        times, frames = self._cached(rel, decode_video)
        query = float(r[f"videos/{key}/from_timestamp"]) + table.column(
            "timestamp"
        ).to_numpy().astype(np.float64)
        return frames_at(
            times, frames, query, tolerance_s=0.5 / self.fps, where=f"{self.root / rel}"
        )

    # -- labels --------------------------------------------------------------------------------
    def _label(self, spec: str, r: dict[str, Any], table: pa.Table, t: int) -> np.ndarray | None:
        """A [T] label from its source, or None when the source is "none"."""
        if spec == "none":
            return None
        if spec == "all":
            out = np.zeros(t, bool)
            out[-1] = True
            return out
        kind, _, key = spec.partition(":")
        if kind == "frame" and key in table.column_names:
            return (
                table.column(key)
                .to_numpy(zero_copy_only=False)
                .astype(np.float64)
                .reshape(t, -1)[:, 0]
            )
        if kind == "episode" and key in r:
            out = np.zeros(t, bool)
            out[-1] = bool(r[key])
            return out
        raise DatasetError(
            f"{self.root}: label source {spec!r}: expected frame:<column>, episode:<column>, "
            "all or none, with the column present"
        )

    def _labels(
        self, r: dict[str, Any], table: pa.Table, state: np.ndarray, action: np.ndarray
    ) -> dict[str, np.ndarray | None]:
        lab, t = self.mapping.labels, len(table)
        got: dict[str, np.ndarray | None] = {
            n: self._label(getattr(lab, n), r, table, t) for n in ("success", "collision", "stuck")
        }
        if lab.progress == "from_success":
            succ = got["success"]
            got["progress"] = (np.arange(1, t + 1) / t) if succ is not None and succ.any() else None
        else:
            got["progress"] = self._label(lab.progress, r, table, t)
        if lab.function is not None:
            module, _, name = lab.function.partition(":")
            fn = getattr(importlib.import_module(module), name)
            extra = fn({"state": state, "action": action, "table": table, "episode": r})
            unknown = set(extra) - set(LABELS)
            if unknown:
                raise DatasetError(
                    f"label function {lab.function}: unknown labels {sorted(unknown)}"
                )
            got.update({k: (None if v is None else np.asarray(v)) for k, v in extra.items()})
        return got

    # -- episodes ------------------------------------------------------------------------------
    def load_episode(self, episode: int, images: bool = True, candidates: bool = False,
                     depth: bool = False) -> Episode:
        """One episode in the shared layouts; unknown labels are zeros named in `unlabelled`."""
        r = self.meta(episode)
        table = self._frames(r)
        m, feats = self.mapping, self.source_info["features"]
        state_raw = column_array(table.column(m.state.key), feats[m.state.key]).reshape(
            len(table), -1
        )
        action_raw = column_array(table.column(m.action.key), feats[m.action.key]).reshape(
            len(table), -1
        )
        labels = self._labels(r, table, state_raw, action_raw)
        t = len(table)

        def label(name: str, dtype: Any) -> np.ndarray:
            v = labels.get(name)
            return np.zeros(t, dtype) if v is None else np.asarray(v).astype(dtype).reshape(t)

        task_index = (
            int(table.column("task_index")[0].as_py()) if "task_index" in table.column_names else 0
        )
        return Episode(
            episode_index=episode,
            task=self.tasks.get(task_index, ""),
            seed=0,
            state=shared_state(m, self.emb, state_raw),
            action=shared_actions(m, self.emb, state_raw, action_raw, 1.0 / self.fps),
            collision=label("collision", bool),
            progress=label("progress", np.float32),
            stuck=label("stuck", bool),
            success=label("success", bool),
            images={self.camera: self._images(r, table)} if images else {},
            config={"source": str(self.root), "source_episode": episode},
            unlabelled=tuple(n for n in LABELS if labels.get(n) is None),
        )
