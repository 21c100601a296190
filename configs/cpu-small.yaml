# cpu-small: the default preset; trains in minutes on one CPU core.
# Pixel encoder: our own jepa-vit. Pretrain it first (`jepa-shield pretrain-encoder --data DIR
# --out ENC`) and pass `--encoder ENC/encoder.pt` to `jepa-shield train`; without a checkpoint
# the encoder has random weights (logged as a warning).
model:
  encoder:
    kind: jepa-vit
    path: null
    image_size: 64
    pool_grid: 2          # 4 visual tokens per frame (+ proprio + goal = 6 per block)
    vit_patch: 8
    vit_dim: 64
    vit_depth: 2
    vit_heads: 4
    vit_max_frames: 4
  predictor:
    dim: 64
    depth: 2
    heads: 4
    mlp_ratio: 4.0
    cond_dim: 64
    dropout: 0.1
    max_blocks: 16
  heads:
    hidden: 64
    ensemble: 4
    mc_samples: 2
    alpha_latent: 1.0
  context_frames: 2
  horizons_s: [0.5, 1.0, 2.0]
  dt: 0.05
  stride: 10            # one predictor block = 10 control steps = 0.5 s
  device: cpu
train:
  lr: 1.0e-3
  weight_decay: 0.05
  batch_size: 32
  epochs: 8
  warmup_steps: 20
  seed: 0
  tf_start: 1.0
  tf_end: 0.0
  tf_anneal: 0.6
  log_every: 10
  ckpt_every: 50
  device: cpu
  embodiments: [sawyer]
  window:
    stride: 2           # a window every 2 control steps
  losses:
    pred: 1.0
    prog: 1.0
    coll: 1.0
    stuck: 1.0
    fail: 1.0
    cal: 0.5
    rank: 0.0
    calibration: mmce
    focal_gamma: 2.0
    focal_alpha: 0.75
    horizon_decay: 0.7
pretrain:
  epochs: 5
  batch_size: 32
  lr: 5.0e-4
  mask_ratio: 0.6
  var_weight: 1.0       # VICReg variance hinge: without it the small encoder collapses
  predictor_dim: 48
  predictor_depth: 2
  ema_start: 0.996
  ema_end: 1.0
  seed: 0
  device: cpu
