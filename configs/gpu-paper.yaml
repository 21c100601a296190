# gpu-paper: the paper's Implementation Details: frozen V-JEPA 2 encoder (local weights),
# T_c = 16 context frames, a ~300M-parameter block-causal AdaLN predictor, AdamW 3e-4 with
# cosine decay, batch 64, 50 epochs. `encoder.path` must be a LOCAL directory holding a
# `save_pretrained` V-JEPA 2 checkpoint (never fetched from a hub).
model:
  encoder:
    kind: vjepa2
    path: weights/vjepa2
    pool_grid: 4          # 16 visual tokens per frame
  predictor:
    dim: 1024
    depth: 20
    heads: 16
    mlp_ratio: 4.0
    cond_dim: 384
    dropout: 0.1
    max_blocks: 40
  heads:
    hidden: 512
    ensemble: 5
    mc_samples: 4
    alpha_latent: 1.0
  context_frames: 16
  horizons_s: [0.5, 1.0, 2.0]
  dt: 0.05
  stride: 2             # one predictor block = 2 control steps = 0.1 s
  device: cuda
train:
  lr: 3.0e-4
  weight_decay: 0.05
  batch_size: 64
  epochs: 50
  warmup_steps: 500
  ckpt_every: 500
  log_every: 50
  num_workers: 4
  device: cuda
  embodiments: [sawyer]
  losses:
    coll: 0.5
    calibration: mmce
