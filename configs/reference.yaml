# reference: the world-model reference run (`jepa-shield reference`), cpu-small's sizes plus the
# extensions beyond the paper: spatial tokens through the predictor (4 x 4 per frame instead of
# 2 x 2; `all_patch_tokens` keeps all 8 x 8), attention pooling in the heads, a residual predictor, padded steps
# marked, per-candidate outcome terms and L_rank on the recorded candidate sets, and an EMA
# target whose memory is relative to the pretraining's length. Ablations: `jepa-shield train
# --ablation NAME` (train/trainer.py ABLATIONS) switches each one back.
model:
  encoder:
    kind: jepa-vit
    path: null
    image_size: 64
    pool_grid: 4          # 16 spatial tokens per frame (8 x 8 patches, 2 x 2 pooled)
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
    residual: true
    action_validity: true
  heads:
    hidden: 64
    ensemble: 4
    mc_samples: 2
    alpha_latent: 1.0
    pool: attention
  context_frames: 2
  horizons_s: [0.5, 1.0, 2.0]
  dt: 0.05
  stride: 10
  device: cpu
train:
  lr: 1.0e-3
  weight_decay: 0.05
  batch_size: 32
  epochs: 6
  warmup_steps: 20
  seed: 0
  tf_start: 1.0
  tf_end: 0.0
  tf_anneal: 0.6
  log_every: 10
  ckpt_every: 50
  device: cpu
  embodiments: [sawyer]
  rank_sets_per_step: 8
  window:
    stride: 2
  losses:
    pred: 1.0
    prog: 1.0
    coll: 1.0
    stuck: 1.0
    fail: 0.5
    cal: 0.5
    rank: 0.2
    cand_coll: 1.0
    cand_stuck: 0.5
    cand_prog: 1.0
    calibration: mmce
    focal_gamma: 2.0
    focal_alpha: 0.75
    horizon_decay: 0.7
pretrain:
  epochs: 6
  batch_size: 32
  lr: 5.0e-4
  mask_ratio: 0.6
  var_weight: 1.0
  predictor_dim: 48
  predictor_depth: 2
  ema_halflife: 0.1     # the target's memory halves every 10% of the run
  world_model_encoder: target
  seed: 0
  device: cpu
