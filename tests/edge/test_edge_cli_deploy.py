"""`jepa-shield keys` / `serve` as real processes, and the deployment benchmark."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _edge_fakes import free_port
from _edge_loop import recovered, run

from jepa_shield.edge import AsyncRanker, ClientConfig, ClientKeys
from jepa_shield.embodiment import load_embodiment
from jepa_shield.eval.deploy import DeployConfig, StandInScorer, run_deploy

CLI = [sys.executable, "-m", "jepa_shield.cli"]


def test_keys_and_serve_commands_work_together(tmp_path: Path) -> None:
    keydir = tmp_path / "keys"
    subprocess.run([*CLI, "keys", "--out", str(keydir)], check=True, capture_output=True)
    assert (keydir / "server.key_secret").exists() and (keydir / "authorized/robot.key").exists()
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    cmd = [*CLI, "serve", "--model", "stand-in", "--keys", str(keydir), "--bind", endpoint]
    # a non-loopback bind is refused without --allow-remote
    bad = subprocess.run([*cmd[:-1], "tcp://0.0.0.0:1"], capture_output=True, text=True)
    assert bad.returncode != 0 and "loopback" in bad.stderr + bad.stdout
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
    emb = load_embodiment("sawyer")
    cfg = ClientConfig(wait_budget_s=0.05, heartbeat_s=0.05)
    try:
        with AsyncRanker(endpoint, ClientKeys.from_dir(keydir), cfg) as ranker:
            log = run(ranker, emb, 200, until=recovered(3))
            assert log.statuses[-1] == "ok", log.counts
            # the served scorer really is the stand-in: check one ranking against it
            from jepa_shield.types import ActionChunks, Observation

            cand = ActionChunks(np.full((3, 4, 10), 0.2) * emb.mask, emb.dt, emb.mask, set_id=99)
            obs = Observation(np.zeros(7), stamp=time.monotonic())
            for _ in range(50):
                try:
                    risk = ranker.score(obs, cand, emb)
                    break
                except Exception:
                    time.sleep(0.02)
            want = StandInScorer().score(obs, cand, emb)
            np.testing.assert_allclose(risk.p_coll, want.p_coll)
    finally:
        proc.terminate()
        proc.wait(10)


def test_deploy_benchmark_measures_both_columns(tmp_path: Path) -> None:
    cfg = DeployConfig(model="stand-in", k=8, horizon_s=0.5, decisions=8, warmup=1)
    report = run_deploy(cfg)
    robot, edge = report.columns.values()
    assert robot["decisions"] == edge["decisions"] == 8
    assert robot["rtt_p50_ms"] == 0.0 and edge["rtt_p50_ms"] > 0.0
    assert edge["rtt_p99_ms"] >= edge["rtt_p50_ms"]
    assert edge["timeout_frac"] < 0.5  # a loopback stand-in answers well inside Delta_max
    for col in (robot, edge):
        assert col["decision_p99_ms"] >= col["decision_p50_ms"] > 0.0
        assert col["decision_p50_ms"] >= col["shield_p50_ms"] > 0.0  # the shield is inside it
        assert col["peak_rss_mib"] > 10.0
    # the table prints every paper row
    from rich.console import Console

    console = Console(record=True, width=200)
    console.print(report.table())
    text = console.export_text()
    for row in ("Encoder latency", "Per-candidate", "p99", "throughput", "Timeout", "Shield"):
        assert row in text
    assert json.loads(report.to_json())["config"]["k"] == 8


@pytest.mark.slow
def test_deploy_benchmark_with_the_world_model() -> None:
    report = run_deploy(DeployConfig(model="preset:cpu-small", decisions=10, warmup=2))
    robot, edge = report.columns.values()
    assert report.model.params > 0
    assert robot["encoder_ms"] > 0 and edge["encoder_ms"] > 0
    assert robot["per_candidate_ms"] > 0
