"""One DDP rank of test_ddp: train a tiny model on synthetic data, save this replica's weights."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))

from _train_helpers import tiny_run

from jepa_shield.train.synthetic import SyntheticWindows
from jepa_shield.train.trainer import fit


def main(out: str) -> None:
    torch.set_num_threads(1)
    cfg = tiny_run(epochs=2, batch_size=8, ckpt_every=100)
    model, summary = fit(cfg, SyntheticWindows(48, cfg.model, seed=0, image_size=16), None, out)
    rank = int(os.environ["RANK"])
    assert summary["world_size"] == 2
    torch.save({k: v.detach().cpu() for k, v in model.state_dict().items()},
               Path(out) / f"rank{rank}.pt")
    torch.distributed.destroy_process_group()


if __name__ == "__main__":
    main(sys.argv[1])
