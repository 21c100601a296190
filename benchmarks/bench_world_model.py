"""World-model scoring speed: batched vs per-candidate, candidates/s, FLOP/s vs peak.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_world_model.py [--preset cpu-small]
        [--k 16] [--device cpu] [--repeats 11]

Measured side by side in one process, batched and sequential runs alternating so
that load drift on a shared machine hits both alike:
(1) `WorldModel.score` of K candidates in ONE call (one batched forward pass) versus K calls of
    `score` with one candidate each: the public scoring code on both sides (validation,
    encoder, MC-dropout rollouts, heads), the comparison a caller without batching would make;
(2) the predictor rollout alone: K candidates in one pass versus K single-candidate rollouts,
    both from the same encoded context;
(3) `score` candidates per second;
(4) the predictor's achieved FLOP/s (FLOPs counted by torch's FlopCounterMode) as a fraction of a
    dense fp32 matrix-multiply peak measured in the same run.
Wall-clock medians; each ratio is the median of the paired per-repeat ratios. The last line is
(1), the target (>= 8x).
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

    singles = [cand.select(np.array([i])) for i in range(k)]
    with torch.inference_mode():
        frames, state, goal = model._observation_tensors(obs)
        ctx = model.encode_context(frames, state)  # [1, C, N, d]: the context of every rollout
        acts = torch.as_tensor(cand.actions, dtype=torch.float32, device=dev)
        e = torch.zeros(1, cfg.emb_dim, device=dev)
        readout = model.readout_blocks(cfg.dt)

        def rollout(idx: slice) -> object:
            a = acts[idx]
            return model._rollout(ctx, state, goal, a, e.expand(a.shape[0], -1), readout)

        score_b, score_s = [], []
        roll_b, roll_s = [], []
        for _ in range(args.repeats):
            score_b.append(timed(lambda: model.score(obs, cand, emb), 1, sync))
            score_s.append(timed(lambda: [model.score(obs, c, emb) for c in singles], 1, sync))
            roll_b.append(timed(lambda: rollout(slice(0, k)), 1, sync))
            roll_s.append(timed(lambda: [rollout(slice(i, i + 1)) for i in range(k)], 1, sync))
        med = statistics.median
        ratio_score = med(q / b for b, q in zip(score_b, score_s, strict=True))
        ratio_roll = med(q / b for b, q in zip(roll_b, roll_s, strict=True))
        t_score, t_batched = med(score_b), med(roll_b)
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
    print(f"score(), K={k} in one call:              {t_score * 1e3:9.2f} ms")
    print(f"score(), {k} calls of K=1:               {med(score_s) * 1e3:9.2f} ms")
    print(f"rollout only, K={k} in one pass:         {t_batched * 1e3:9.2f} ms")
    print(f"rollout only, {k} passes of K=1:         {med(roll_s) * 1e3:9.2f} ms  "
          f"(batched/sequential {ratio_roll:.1f}x)")
    print(f"score(): {k / t_score:.0f} candidates/s ({mc} MC rollouts each, "
          f"{k * mc / t_score:.0f} rollouts/s)")
    print(f"predictor FLOPs per batched rollout {flops / 1e9:.3f} GFLOP, achieved "
          f"{achieved / 1e9:.2f} GFLOP/s; dense {args.matmul_n}^3 fp32 matmul peak "
          f"{peak / 1e9:.2f} GFLOP/s; fraction {achieved / peak:.3f}")
    print(f"score() batched vs {k} per-candidate calls (median of {args.repeats} paired runs): "
          f"{ratio_score:.1f}x")


if __name__ == "__main__":
    main()
