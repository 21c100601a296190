"""Reading a LeRobot v3.0 dataset that jepa-shield did not write: video frames, the robot mapping
to the shared layouts through the kinematics, labels, and training on it."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
import yaml
from _lerobot_layout import CAMERA, FPS, MAPPING, TASKS, write_dataset

from jepa_shield.data import DatasetError
from jepa_shield.data.lerobot_source import LeRobotSource, open_dataset
from jepa_shield.data.mapping import RobotMapping
from jepa_shield.embodiment import load_embodiment
from jepa_shield.embodiment.forward import ee_position
from jepa_shield.types import EE_ANGULAR, EE_LINEAR, GRIPPER


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict]:
    root = tmp_path_factory.mktemp("lerobot")
    truth = write_dataset(root / "ds")
    mapping = root / "panda.yaml"
    mapping.write_text(MAPPING)
    return root / "ds", mapping, truth


def _jacobian_twist(q: np.ndarray, qd: np.ndarray, h: float = 1e-5) -> np.ndarray:
    """Linear tool velocity J(q) qd [T, 3] from per-joint central differences of ee_position."""
    emb = load_embodiment("panda")
    zeros = (np.zeros((len(q), 3)), np.zeros(len(q)))
    v = np.zeros((len(q), 3))
    for j in range(q.shape[1]):
        dq = np.zeros_like(q)
        dq[:, j] = h
        dp = ee_position(emb, q + dq, *zeros) - ee_position(emb, q - dq, *zeros)
        v += dp / (2 * h) * qd[:, j : j + 1]
    return v


def test_needs_a_mapping_and_checks_it(source: tuple[Path, Path, dict], tmp_path: Path) -> None:
    root, mapping, _ = source
    with pytest.raises(DatasetError, match="mapping file"):
        open_dataset(root)
    bad = tmp_path / "bad.yaml"
    bad.write_text(MAPPING.replace("type: joint_velocity", "type: torque"))
    with pytest.raises(DatasetError, match=r"bad\.yaml"):
        open_dataset(root, bad)
    m = RobotMapping.load(mapping).model_copy(update={"camera": "observation.images.missing"})
    with pytest.raises(DatasetError, match="camera"):
        LeRobotSource(root, m)


def test_episodes_in_the_shared_layouts(source: tuple[Path, Path, dict]) -> None:
    root, mapping, truth = source
    r = open_dataset(root, mapping)
    assert isinstance(r, LeRobotSource) and r.episode_indices == list(range(6))
    assert r.info["robot_type"] == "panda" and r.fps == FPS
    assert f"observation.images.{CAMERA.removeprefix('observation.images.')}" in r.features
    emb = load_embodiment("panda")
    for e in (0, 3):
        ep, src = r.load_episode(e), truth[e]
        t = len(src["q"])
        assert ep.length == t and ep.task == TASKS[e % 2] and ep.state.shape == (t, 18)
        q = src["q"].astype(np.float64)
        want_p = ee_position(emb, q, np.zeros((t, 3)), np.zeros(t))
        np.testing.assert_allclose(ep.state[:, 0:3], want_p, atol=1e-5)
        np.testing.assert_allclose(ep.state[:, 3], src["width"] / 0.08, atol=1e-6)
        v = _jacobian_twist(q, src["qd"].astype(np.float64))
        np.testing.assert_allclose(ep.action[:, EE_LINEAR], v, atol=1e-4)
        # The angular part integrates to the tool's rotation: one step of qd rotates the tool
        # by about omega * dt (first order), checked on the recorded joint path.
        assert (
            np.all(np.isfinite(ep.action[:, EE_ANGULAR]))
            and np.abs(ep.action[:, EE_ANGULAR]).max() > 0.01
        )
        np.testing.assert_array_equal(ep.action[:, GRIPPER], 2 * src["grip"] - 1)
        assert np.array_equal(ep.success, src["success"]) and ep.unlabelled[:2] == (
            "collision",
            "stuck",
        )
        if src["success"].any():
            np.testing.assert_allclose(ep.progress, np.arange(1, t + 1) / t, atol=1e-6)
        else:
            assert "progress" in ep.unlabelled
        frames = ep.images["top_rgb"]
        assert frames.shape == src["frames"].shape and frames.dtype == np.uint8
        err = np.abs(frames.astype(int) - src["frames"].astype(int))
        assert err.mean() < 5.0, err.mean()  # h264 at crf 18, 4:2:0 chroma: the right frame, lossy
        other = np.abs(frames[1:].astype(int) - src["frames"][:-1].astype(int)).mean()
        assert other > 3 * err.mean()  # off by one frame would be far worse


def test_angular_velocity_matches_the_rotation_it_causes(source: tuple[Path, Path, dict]) -> None:
    from jepa_shield.data.mapping import _angular
    from jepa_shield.embodiment.forward import ee_frame

    root, mapping, truth = source
    ep, src = open_dataset(root, mapping).load_episode(1), truth[1]
    emb, q, qd = load_embodiment("panda"), src["q"].astype(np.float64), src["qd"].astype(np.float64)
    h = 1e-3
    _, r1 = ee_frame(emb, q + h * qd)
    _, r0 = ee_frame(emb, q)
    np.testing.assert_allclose(ep.action[:, EE_ANGULAR], _angular(r1, r0) / h, atol=2e-3)


def test_train_on_it_from_the_command_line(source: tuple[Path, Path, dict], tmp_path: Path,
                                           caplog: pytest.LogCaptureFixture) -> None:
    from typer.testing import CliRunner

    from jepa_shield.cli import app

    root, mapping, _ = source
    cfg = {
        "model": {
            "encoder": {
                "kind": "jepa-vit",
                "image_size": 32,
                "pool_grid": 2,
                "vit_patch": 8,
                "vit_dim": 16,
                "vit_depth": 1,
                "vit_heads": 2,
                "vit_max_frames": 2,
            },
            "predictor": {
                "dim": 32,
                "depth": 1,
                "heads": 2,
                "cond_dim": 32,
                "dropout": 0.0,
                "max_blocks": 8,
            },
            "heads": {"hidden": 32, "ensemble": 2, "mc_samples": 1},
            "context_frames": 2,
            "stride": 10,
            "horizons_s": [0.5, 1.0],
        },
        "train": {
            "lr": 3e-3,
            "batch_size": 16,
            "epochs": 1,
            "warmup_steps": 1,
            "log_every": 1,
            "window": {"stride": 4},
        },
    }
    (tmp_path / "cfg.yaml").write_text(yaml.safe_dump(cfg))
    run = tmp_path / "run"
    with caplog.at_level(logging.WARNING):
        res = CliRunner().invoke(
            app,
            [
                "train",
                "--config",
                str(tmp_path / "cfg.yaml"),
                "--data",
                str(root),
                "--mapping",
                str(mapping),
                "--out",
                str(run),
            ],
        )
    assert res.exit_code == 0, res.output + repr(res.exception)
    assert (run / "model.pt").exists()
    summary = json.loads((run / "summary.json").read_text())
    assert summary["untrained_heads"] == ["coll", "stuck"] and summary["step"] >= 1
    assert "heads untrained: coll, stuck" in res.output
    assert any("coll, stuck head(s)" in r.getMessage() for r in caplog.records)
    rows = (run / "metrics.csv").read_text().splitlines()
    assert len(rows) > 1 and np.isfinite(summary["val"]["pred"])
