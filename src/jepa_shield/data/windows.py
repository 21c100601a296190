"""Training windows: (context frames, action chunk, future frames/state at the horizons, labels).

Splits are by episode, never by window, so that no training window shares an episode with an
evaluation window: 70 % train, 15 % test and 15 % held out for validation, with the calibration
split carved from that held-out part (disjoint from train and test).

Windows at the end of an episode (fewer than H actions or a horizon past the last row) are, with
`end_policy="pad"` (default), kept: the action chunk is padded with zeros (the robot holds still)
and marked in "action_mask" [H]; a future frame past the end is the last recorded frame, marked
in "future_mask" [n_h]; labels cover the steps that exist. Without them a model would never see
the steps just before success, since a successful episode ends at success. `end_policy="drop"`
keeps only windows whose chunk and horizons all lie inside the episode.

Context frames before the start of the episode repeat its first frame.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch.utils.data import Dataset

from jepa_shield.config import config, preset
from jepa_shield.data.episode import DatasetError, Episode
from jepa_shield.data.lerobot_source import open_dataset

Split = Literal["train", "val", "calib", "test"]
SPLITS: tuple[str, ...] = ("train", "val", "calib", "test")


def split_episodes(
    n_episodes: int,
    seed: int = 0,
    train_fraction: float = 0.70,
    test_fraction: float = 0.15,
    calib_share: float = 0.5,
) -> dict[str, list[int]]:
    """Episode indices 0..n-1 -> {"train", "val", "calib", "test"}, disjoint, covering all.

    The part that is neither train nor test (15 %) is split into val and calib (`calib_share`
    of it to calib). Deterministic in `seed`.
    """
    if (
        n_episodes < 0
        or not (0 < train_fraction < 1)
        or not (0 <= test_fraction < 1 - train_fraction + 1e-12)
    ):
        raise DatasetError(
            f"split_episodes: bad arguments n={n_episodes}, train={train_fraction}, "
            f"test={test_fraction}"
        )
    order = np.random.default_rng(seed).permutation(n_episodes)
    n_train = round(train_fraction * n_episodes)
    n_test = round(test_fraction * n_episodes)
    if n_episodes >= 4:  # every split non-empty as soon as there are enough episodes
        n_train = min(max(n_train, 1), n_episodes - 3)
        n_test = min(max(n_test, 1), n_episodes - n_train - 2)
    held = order[n_train + n_test :]
    n_calib = round(calib_share * len(held))
    if len(held) >= 2:
        n_calib = min(max(n_calib, 1), len(held) - 1)
    parts = {
        "train": order[:n_train],
        "test": order[n_train : n_train + n_test],
        "calib": held[:n_calib],
        "val": held[n_calib:],
    }
    return {name: sorted(int(i) for i in parts[name]) for name in SPLITS}


@config
class WindowConfig:
    """How windows are cut. Steps are control steps (dt = 1/fps, 0.05 s on Meta-World)."""

    context_frames: int = 2  # T_c
    horizon_steps: int = 40  # H: action chunk length (2 s at 20 Hz)
    horizons: tuple[int, ...] = (10, 20, 40)  # steps h at which future frames/state are served
    stride: int = 1  # distance between window starts
    camera: str | None = None  # None: the dataset's first camera
    end_policy: Literal["pad", "drop"] = "pad"
    split_seed: int = 0
    mapping: str | None = None  # robot mapping file of LeRobot datasets not written by jepa-shield
    depth: bool = False  # frames carry depth as a 4th channel (`depth_channel`)

    def validate(self) -> None:
        if self.context_frames < 1 or self.horizon_steps < 1 or self.stride < 1:
            raise DatasetError(
                f"WindowConfig: context_frames, horizon_steps, stride must be >= 1: {self}"
            )
        if not self.horizons or min(self.horizons) < 1 or max(self.horizons) > self.horizon_steps:
            raise DatasetError(
                f"WindowConfig.horizons {self.horizons}: each in [1, "
                f"horizon_steps={self.horizon_steps}]"
            )
        if self.end_policy not in ("pad", "drop"):
            raise DatasetError(f"WindowConfig.end_policy: 'pad' or 'drop', got {self.end_policy!r}")

    @staticmethod
    def preset(name: str) -> WindowConfig:
        presets = {
            "cpu-small": WindowConfig(
                context_frames=2, horizon_steps=20, horizons=(10, 20), stride=2
            ),
            "paper": WindowConfig(
                context_frames=4, horizon_steps=40, horizons=(10, 20, 40), stride=1
            ),
        }
        return preset(presets, name, "window")


def _default_embedding(robot_type: str) -> np.ndarray:
    from jepa_shield.embodiment import load_embodiment
    from jepa_shield.embodiment.embedding import embed

    return np.asarray(embed(load_embodiment(robot_type)), dtype=np.float32)


class WindowDataset(Dataset[dict[str, torch.Tensor]]):
    """TrainBatch items (the keys `WorldModel.forward` reads) from one split's episodes, in memory.

    `emb` overrides the embodiment embedding (default: `embed()` of the dataset's robot_type).
    `episodes` overrides the split (an explicit list of committed episode indices).
    """

    def __init__(
        self,
        root: str | Path,
        split: Split,
        cfg: WindowConfig | None = None,
        emb: np.ndarray | None = None,
        episodes: list[int] | None = None,
    ) -> None:
        self.cfg = cfg or WindowConfig()
        self.cfg.validate()
        self.reader = open_dataset(root, self.cfg.mapping)
        if split not in SPLITS:
            raise DatasetError(f"split {split!r}: expected one of {SPLITS}")
        committed = self.reader.episode_indices
        if episodes is None:
            # Splits are drawn over positions in the committed list, so a partial dataset splits
            # too.
            positions = split_episodes(len(committed), self.cfg.split_seed)[split]
            episodes = [committed[p] for p in positions]
        self.episodes = list(episodes)
        self._eps: dict[int, Episode] = {
            e: self.reader.load_episode(e, candidates=False, depth=self.cfg.depth)
            for e in self.episodes
        }
        if self.cfg.depth and any(ep.depth is None for ep in self._eps.values()):
            raise DatasetError(
                f"{root}: WindowConfig.depth is set, but the dataset records no depth"
            )
        cams = [
            k.removeprefix("observation.images.")
            for k in self.reader.features
            if k.startswith("observation.images.")
        ]
        if not cams:
            raise DatasetError(f"{root}: no camera images in the dataset")
        self.camera = self.cfg.camera or cams[0]
        if self.camera not in cams:
            raise DatasetError(f"WindowConfig.camera {self.camera!r}: dataset has {cams}")
        self.emb = np.asarray(
            emb if emb is not None else _default_embedding(self.reader.info["robot_type"]),
            np.float32,
        )
        self.index = self._windows()  # [N, 2] (episode, t)

    def _windows(self) -> np.ndarray:
        reach = max(self.cfg.horizon_steps, max(self.cfg.horizons))
        rows = []
        for e in self.episodes:
            t_len = self._eps[e].length
            last = t_len - 1 if self.cfg.end_policy == "pad" else t_len - 1 - reach
            starts = np.arange(0, last + 1, self.cfg.stride)
            rows.append(np.stack([np.full(len(starts), e), starts], axis=1))
        return np.concatenate(rows).astype(np.int64) if rows else np.zeros((0, 2), np.int64)

    def __len__(self) -> int:
        return int(self.index.shape[0])

    def episode(self, e: int) -> Episode:
        """Episode e of the dataset as the windows read it (loaded once)."""
        return self._eps[e]

    def frames(self, ep: Episode, rows: np.ndarray) -> torch.Tensor:
        """The camera's frames at `rows`, [n, 3 (+1 depth), S, S] in [0, 1]."""
        depth = ep.depth[rows] if self.cfg.depth and ep.depth is not None else None
        return frames_tensor(ep.images[self.camera][rows], depth)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        e, t = (int(x) for x in self.index[i])
        ep = self._eps[e]
        cfg, n = self.cfg, ep.length
        h = cfg.horizon_steps
        ctx = np.clip(np.arange(t - cfg.context_frames + 1, t + 1), 0, n - 1)  # [T_c], oldest first
        fut_t = np.asarray([t + k for k in cfg.horizons])  # [n_h]
        fut = np.minimum(fut_t, n - 1)
        actions = np.zeros((h, ep.action.shape[1]), np.float32)  # [H, A]
        valid = min(h, n - t)
        actions[:valid] = ep.action[t : t + valid]
        goal = ep.goal[t] if ep.goal is not None else np.zeros(0, np.float32)
        end = t + valid  # labels of rows t..end-1 are outcomes within (t, t+H]
        return {
            "frames": self.frames(ep, ctx),
            "state": torch.from_numpy(ep.state[t].astype(np.float32)),
            "goal": torch.from_numpy(np.asarray(goal, np.float32)),
            "actions": torch.from_numpy(actions),
            "action_mask": torch.from_numpy(np.arange(h) < valid),
            "future_frames": self.frames(ep, fut),
            "future_state": torch.from_numpy(ep.state[fut].astype(np.float32)),
            "future_mask": torch.from_numpy(fut_t <= n - 1),
            "emb": torch.from_numpy(self.emb),
            "y_coll": torch.tensor(float(ep.collision[t:end].any())),
            "y_stuck": torch.tensor(float(ep.stuck[t:end].any())),
            "y_fail": torch.tensor(float(ep.failure)),
            "y_prog": torch.tensor(float(ep.progress[end - 1])),
            "label_mask": label_mask(ep),
            "episode": torch.tensor(e, dtype=torch.int64),
            "t": torch.tensor(t, dtype=torch.int64),
        }


# The label each head learns from, in HEADS order (prog, coll, stuck, fail).
_HEAD_LABELS = ("progress", "collision", "stuck", "success")


def label_mask(ep: Episode) -> torch.Tensor:
    """[4] float: 1 where the episode has the head's label (HEADS order), 0 where it is unknown."""
    return torch.tensor([float(name not in ep.unlabelled) for name in _HEAD_LABELS])


# Depth as an input channel: metres / DEPTH_RANGE_M clipped to [0, 1] (the simulators clip the
# background at 3 m).
DEPTH_RANGE_M = 3.0


def depth_channel(depth: np.ndarray) -> np.ndarray:
    """[N, S, S] metres -> [N, 1, S, S] float32 in [0, 1]."""
    return np.clip(np.nan_to_num(depth, nan=DEPTH_RANGE_M) / DEPTH_RANGE_M, 0.0, 1.0)[
        :, None
    ].astype(np.float32)


def frames_tensor(rgb: np.ndarray, depth: np.ndarray | None = None) -> torch.Tensor:
    """[N, S, S, 3] uint8 (and depth [N, S, S] m) -> [N, 3 (+1), S, S] float32 in [0, 1]."""
    x = torch.from_numpy(np.ascontiguousarray(rgb.transpose(0, 3, 1, 2))).float().div_(255.0)
    return x if depth is None else torch.cat([x, torch.from_numpy(depth_channel(depth))], dim=1)


class PooledWindows(Dataset[dict[str, torch.Tensor]]):
    """The windows of one split of several datasets (one per embodiment), served as one dataset.

    Each part keeps its own episode split (drawn over that dataset's episodes with the same
    `split_seed`, so splits stay disjoint within every dataset) and its own e_rob: every item's
    "emb" is the embedding of the robot that recorded it, and "dataset" [] int64 says which part
    it came from. The parts must agree on what the world model reads: control rate, state and
    goal widths, and frame size, else a `DatasetError` names the mismatch (the shared 18-d state
    layout makes state widths equal across the built-in adapters).
    """

    def __init__(
        self,
        roots: list[str | Path] | tuple[str | Path, ...],
        split: Split,
        cfg: WindowConfig | None = None,
        embs: dict[str, np.ndarray] | None = None,
    ) -> None:
        if not roots:
            raise DatasetError("PooledWindows: no dataset directories")
        self.cfg = cfg or WindowConfig()
        self.parts: list[WindowDataset] = []
        for root in roots:
            robot = open_dataset(root, self.cfg.mapping).info["robot_type"]
            emb = (embs or {}).get(robot)
            self.parts.append(WindowDataset(root, split, self.cfg, emb=emb))
        _check_compatible(self.parts, [str(r) for r in roots])
        self.robot_types: tuple[str, ...] = tuple(p.reader.info["robot_type"] for p in self.parts)
        self._offsets = np.cumsum([0, *(len(p) for p in self.parts)])  # [P+1]

    @property
    def embeddings(self) -> dict[str, np.ndarray]:
        """robot_type -> the e_rob its items carry (what a model trained on them has seen)."""
        out: dict[str, np.ndarray] = {}
        for robot, part in zip(self.robot_types, self.parts, strict=True):
            if robot in out and not np.array_equal(out[robot], part.emb):
                raise DatasetError(
                    f"PooledWindows: two datasets of {robot!r} with different embeddings"
                )
            out[robot] = part.emb
        return out

    def __len__(self) -> int:
        return int(self._offsets[-1])

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        if not 0 <= i < len(self):
            raise IndexError(i)
        p = int(np.searchsorted(self._offsets, i, side="right")) - 1
        item = self.parts[p][i - int(self._offsets[p])]
        item["dataset"] = torch.tensor(p, dtype=torch.int64)
        return item


def _check_compatible(parts: list[WindowDataset], names: list[str]) -> None:
    """The pooled datasets agree on everything a batch needs to stack (shapes) and on the rate."""
    ref = parts[0]
    for part, name in zip(parts[1:], names[1:], strict=True):
        if not np.isclose(part.reader.fps, ref.reader.fps):
            raise DatasetError(
                f"{name}: {part.reader.fps} fps, {names[0]} has {ref.reader.fps} (windows are in "
                f"control steps)"
            )
        keys = {"state": "observation.state", "goal": "observation.goal"}
        for what, key in keys.items():
            a, b = _shape(part, key), _shape(ref, key)
            if a != b:
                raise DatasetError(
                    f"{name}: {what} shape {a}, {names[0]} has {b}; pooled data must share the "
                    f"layout"
                )
        a, b = (
            _shape(part, f"observation.images.{part.camera}"),
            _shape(ref, f"observation.images.{ref.camera}"),
        )
        if a != b:
            raise DatasetError(f"{name}: frames of shape {a}, {names[0]} has {b}")


def _shape(part: WindowDataset, key: str) -> list[int] | None:
    shape = part.reader.features.get(key, {}).get("shape")
    return list(shape) if shape is not None else None
