"""World-model scoring speed: batched vs per-candidate rollout, candidates/s, FLOP/s vs peak.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_world_model.py [--preset cpu-small]
        [--k 16] [--device cpu] [--repeats 5]

Measured side by side in one process (DESIGN.md): (1) the predictor rollout of K candidates in
ONE batched forward pass versus K sequential single-candidate rollouts from the same encoded
context; (2) `WorldModel.score` candidates per second (encoder + rollout x MC samples + heads);
(3) the predictor's achieved FLOP/s (FLOPs counted by torch's FlopCounterMode) as a fraction of
a dense fp32 matrix-multiply peak measured in the same run. The last line is the batched /
sequential speed ratio (target >= 8).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from types import SimpleNamespace

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from jepa_shield.types import ACTION_DIM, ActionChunks, Observation
from jepa_shield.world_model import WorldModel, model_preset


def timed(fn: Callable[[], object], repeats: int, sync: Callable[[], None]) -> float:
    """Median wall time of `fn` in seconds (after one warm-up call)."""
    fn()
    sync()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def matmul_peak(device: str, n: int, repeats: int, sync: Callable[[], None]) -> float:
    a = torch.randn(n, n, device=device)
    b = torch.randn(n, n, device=device)
    t = timed(lambda: a @ b, repeats, sync)
    return 2 * n**3 / t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="cpu-small")
    ap.add_argument("--k", type=int, default=16)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--repeats", type=int, default=11)
    ap.add_argument("--matmul-n", type=int, default=1024)
    args = ap.parse_args()
    torch.manual_seed(0)
    dev = args.device
    sync = torch.cuda.synchronize if dev.startswith("cuda") else (lambda: None)

    cfg = model_preset(args.preset)
    # Random weights: speed does not depend on them. The `state` encoder stands in for encoders
    # whose weights live elsewhere (HF directories); the encoder runs once per step anyway.
    enc = cfg.encoder if cfg.encoder.kind in ("state", "jepa-vit") else {"kind": "state"}
    cfg = cfg.model_validate({**cfg.model_dump(), "encoder": enc, "device": dev})
    model = WorldModel(cfg, trained_embodiments=["sawyer"],
                       embedder=lambda e: np.zeros(cfg.emb_dim, np.float32)).to(dev).eval()
    rng = np.random.default_rng(0)
    k = args.k
    h = max(cfg.horizon_steps(cfg.dt))
    obs = Observation(
        state=rng.normal(size=cfg.state_dim),
        rgb=rng.integers(0, 255, size=(cfg.context_frames, cfg.encoder.image_size,
                                       cfg.encoder.image_size, 3), dtype=np.uint8),
        goal=rng.normal(size=cfg.goal_dim),
    )
    mask = np.zeros(ACTION_DIM, bool)
    mask[3:6] = mask[9] = True
    cand = ActionChunks(rng.uniform(-0.5, 0.5, (k, h, ACTION_DIM)) * mask, dt=cfg.dt, mask=mask)
    emb = SimpleNamespace(name="sawyer", dt=cfg.dt)

    with torch.no_grad():
        frames, state, goal = model._observation_tensors(obs)
        ctx = model.encode_context(frames, state)
        acts = torch.as_tensor(cand.actions, dtype=torch.float32, device=dev)
        e = torch.zeros(1, cfg.emb_dim, device=dev)
        readout = model.readout_blocks(cfg.dt)

        def rollout(idx: slice) -> object:
            n = acts[idx].shape[0]
            return model._rollout(ctx.expand(n, -1, -1, -1), state.expand(n, -1),
                                  goal.expand(n, -1), acts[idx], e.expand(n, -1), readout)

        # Alternate the two so that load drift on a shared machine hits both alike.
        pairs = [
            (
                timed(lambda: rollout(slice(0, k)), 1, sync),
                timed(lambda: [rollout(slice(i, i + 1)) for i in range(k)], 1, sync),
            )
            for _ in range(args.repeats)
        ]
        t_batched = statistics.median(b for b, _ in pairs)
        t_seq = statistics.median(q for _, q in pairs)
        ratio = statistics.median(q / b for b, q in pairs)
        t_score = timed(lambda: model.score(obs, cand, emb), args.repeats, sync)
        with FlopCounterMode(display=False) as fc:
            rollout(slice(0, k))
        flops = fc.get_total_flops()
    peak = matmul_peak(dev, args.matmul_n, args.repeats, sync)
    achieved = flops / t_batched
    n_params = sum(p.numel() for p in model.predictor.parameters())
    mc = cfg.heads.mc_samples
    print(f"device {dev}, threads {torch.get_num_threads()}, preset {args.preset}, "
          f"predictor {n_params / 1e6:.2f} M params, K={k}, rollout {readout[-1]} blocks, "
          f"{model.predictor.tokens_per_block} tokens/block")
    print(f"batched rollout (one pass, K={k}):     {t_batched * 1e3:9.2f} ms")
    print(f"sequential rollout ({k} x K=1):         {t_seq * 1e3:9.2f} ms")
    print(f"score(): {t_score * 1e3:.2f} ms per step = {k / t_score:.0f} candidates/s "
          f"({mc} MC rollouts each, {k * mc / t_score:.0f} rollouts/s)")
    print(f"predictor FLOPs per batched rollout {flops / 1e9:.3f} GFLOP, achieved "
          f"{achieved / 1e9:.2f} GFLOP/s; dense {args.matmul_n}^3 fp32 matmul peak "
          f"{peak / 1e9:.2f} GFLOP/s; fraction {achieved / peak:.3f}")
    print(f"batched vs sequential speed-up (median of {args.repeats} paired runs): {ratio:.1f}x")


if __name__ == "__main__":
    main()
