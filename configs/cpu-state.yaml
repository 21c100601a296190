# cpu-state: the fast baseline; the low-dimensional state as tokens, no pixels.
model:
  encoder:
    kind: state
    state_token_dim: 8
  predictor: {dim: 64, depth: 2, heads: 4, cond_dim: 64, dropout: 0.1, max_blocks: 16}
  heads: {hidden: 64, ensemble: 4, mc_samples: 2, alpha_latent: 1.0}
  horizons_s: [0.5, 1.0, 2.0]
  dt: 0.05
  stride: 10
train:
  batch_size: 64
  epochs: 10
  embodiments: [sawyer]
