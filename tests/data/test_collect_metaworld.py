"""End to end on the Meta-World adapter: tiny episodes by default, the real CLI when slow."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("metaworld")

from jepa_shield.collect import CollectConfig, collect_episode, simulator_for
from jepa_shield.data import DatasetReader

TINY = {"suite": "mw-wall", "candidate_every": 4, "k": 3, "horizon_s": 0.2, "max_steps": 9}


def test_tiny_metaworld_episode() -> None:
    from jepa_shield.sim.metaworld_env import MetaWorldEnv, SimConfig
    from jepa_shield.sim.suite import episodes

    spec = episodes("mw-wall", 1)[0]
    cfg = CollectConfig(episodes=1, **TINY)  # type: ignore[arg-type]
    with MetaWorldEnv(spec.task, SimConfig(**cfg.sim)) as env:
        ep, timing = collect_episode(env, spec, 0, cfg, simulator_for("mw10"), "corner")
        plain, _ = collect_episode(
            env, spec, 0, replace(cfg, candidate_every=0), simulator_for("mw10"), "corner"
        )
    assert ep.task == "reach-wall" and ep.length == 9 and timing.n_candidates == 6
    assert ep.images["corner"].shape == (9, 64, 64, 3) and ep.depth is not None
    assert ep.state.shape == (9, 18) and ep.goal is not None and ep.goal.shape == (9, 3)
    assert np.all((ep.progress >= 0) & (ep.progress <= 1))
    assert ep.images["corner"].std() > 0  # a rendered scene, not a blank frame
    assert "camera" in ep.config and np.shape(ep.config["camera"]["intrinsics"]) == (3, 3)
    c = ep.candidates
    assert c is not None and list(c.frame_index) == [4, 8] and c.actions.shape == (2, 3, 4, 10)
    # Candidate 0 is the base policy run ahead on a copy: exactly what it then executed.
    assert np.allclose(c.actions[0, 0], ep.action[4:8])
    # Proposing and labelling candidates from snapshots leaves the trajectory bit-identical,
    # and a second episode on the same env (reset by seed) repeats the first.
    assert np.array_equal(plain.action, ep.action) and np.array_equal(plain.state, ep.state)
    assert np.array_equal(plain.images["corner"], ep.images["corner"])
    assert plain.candidates is None


def _cli(out: Path, episodes: int, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "jepa_shield.cli",
        "collect",
        "--out",
        str(out),
        "--suite",
        "mw-wall",
        "--episodes",
        str(episodes),
        "--candidate-every",
        "5",
        "--k",
        "4",
        "--horizon-s",
        "0.25",
        "--max-steps",
        "15",
        *extra,
    ]


@pytest.mark.slow
def test_cli_sigkill_resume_and_workers(tmp_path: Path) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    ref = tmp_path / "ref"
    subprocess.run(_cli(ref, 6, "--workers", "2"), check=True, env=env, capture_output=True)
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        _cli(out, 6), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 300
        while proc.poll() is None and time.monotonic() < deadline:
            try:
                if len(DatasetReader(out)) >= 2:
                    break
            except Exception:
                pass
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    part = DatasetReader(out)
    assert 2 <= len(part) < 6
    full = DatasetReader(ref)
    assert all(part.load_episode(e).equals(full.load_episode(e)) for e in part.episode_indices)
    subprocess.run(_cli(out, 6, "--resume"), check=True, env=env, capture_output=True)
    done = DatasetReader(out)
    assert done.episode_indices == full.episode_indices == list(range(6))
    assert all(done.load_episode(e).equals(full.load_episode(e)) for e in range(6))
