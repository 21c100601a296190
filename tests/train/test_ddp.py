"""DistributedDataParallel under torchrun: 2 CPU processes (gloo) keep identical replicas."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from _train_helpers import tiny_run

from jepa_shield.world_model import WorldModel

WORKER = Path(__file__).parent / "_ddp_worker.py"


@pytest.mark.slow
def test_two_gloo_ranks_keep_identical_parameters(tmp_path: Path) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
           str(WORKER), str(tmp_path)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    a = torch.load(tmp_path / "rank0.pt")
    b = torch.load(tmp_path / "rank1.pt")
    last = torch.load(tmp_path / "ckpt_last.pt", weights_only=False)["model"]
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)  # bit-identical replicas
        torch.testing.assert_close(a[k], last[k], rtol=0, atol=0)  # rank 0 wrote its replica
    torch.manual_seed(0)  # the trainer's seed: the common initialisation
    init = WorldModel(tiny_run().model).state_dict()
    assert any(not torch.equal(a[k], init[k]) for k in a if a[k].is_floating_point())
    assert (tmp_path / "model.pt").exists()
