"""`WorldModel`: frozen encoder + block-causal AdaLN predictor + risk heads, as a `Scorer`.

`score(obs, cand, emb)` encodes the observation once, rolls all K candidates (times the
MC-dropout samples) out in ONE batched forward pass (the observation's history blocks once per
MC sample, shared by the K candidates) and returns the `RiskEstimate`
(p_prog, p_coll, p_stuck, p_fail, u) per candidate. `forward(batch, teacher_forcing)` is the
training path over a `TrainBatch` dict (`data/windows.py`) and returns what the losses need.

Candidate chunks shorter than the longest horizon are continued with zero commands, marked as
padding when the predictor reads action validity (`predictor.action_validity`); longer ones are
cut at it: the model predicts the horizons {h1, h2, h3} only.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from jepa_shield.types import ActionChunks, InputError, Observation, RiskEstimate, ScorerUnavailable
from jepa_shield.world_model.config import HEADS, WorldModelConfig
from jepa_shield.world_model.encoders import (
    Encoder,
    EncoderConfig,
    JepaViTEncoder,
    VideoViT,
    build_encoder,
)
from jepa_shield.world_model.heads import RiskHeads, uncertainty
from jepa_shield.world_model.predictor import Drop, Predictor, Rollout

log = logging.getLogger(__name__)

Embedder = Callable[[Any], np.ndarray]
CHECKPOINT_FORMAT = 1


def default_embedder(emb: Any) -> np.ndarray:
    """e_rob as a vector, from the embodiment package (`embodiment.embedding.embed`)."""
    try:
        from jepa_shield.embodiment.embedding import embed
    except ImportError as e:  # the embedding module ships with the embodiment package
        raise ScorerUnavailable(f"no embodiment embedding available: {e}", status="error") from e
    return np.asarray(embed(emb), dtype=np.float32)


class WorldModel(nn.Module):
    """E (frozen) -> F (block-causal, AdaLN on actions and e_rob) -> R (heads, u)."""

    def __init__(
        self,
        cfg: WorldModelConfig,
        encoder: Encoder | None = None,
        trained_embodiments: Iterable[str] = (),
        embedder: Embedder | None = None,
    ) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = encoder if encoder is not None else build_encoder(cfg.encoder, cfg.state_dim)
        self.predictor = Predictor(
            cfg.predictor,
            n_vis=self.encoder.n_tokens,
            enc_dim=self.encoder.dim,
            state_dim=cfg.state_dim,
            goal_dim=cfg.goal_dim,
            action_in=cfg.stride * (cfg.action_dim + int(cfg.predictor.action_validity)),
            emb_dim=cfg.emb_dim,
            pool=cfg.heads.pool,
        )
        self.heads = RiskHeads(
            cfg.heads,
            len(cfg.horizons_s),
            3 * cfg.predictor.dim,
            cfg.emb_dim,
            cfg.predictor.dropout,
        )
        self.trained_embodiments: tuple[str, ...] = tuple(sorted(set(trained_embodiments)))
        # e_rob of each trained embodiment as seen in training: a spec edited since then gives
        # a different vector, and the model has never seen that robot.
        self.trained_embeddings: dict[str, np.ndarray] = {}
        self.allow_unseen_embodiments = False
        self.embedder: Embedder = embedder or default_embedder
        self.feature_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None

    # ------------------------------------------------------------------------------------
    # shared pieces
    # ------------------------------------------------------------------------------------
    @property
    def device(self) -> torch.device:
        return self.predictor.pos_block.device

    def readout_blocks(self, dt: float) -> tuple[int, ...]:
        """1-based rollout blocks at which the horizons are read out."""
        return tuple(-(-h // self.cfg.stride) for h in self.cfg.horizon_steps(dt))

    @torch.no_grad()
    def encode(self, frames: torch.Tensor | None, state: torch.Tensor) -> torch.Tensor:
        """Frozen features of a batch of frames [B, 3, S, S] (or states [B, d_s]) -> [B, N, d]."""
        if self.feature_fn is not None and frames is not None:
            return self.feature_fn(frames, state)
        return self.encoder(frames, state)

    def encode_context(self, frames: torch.Tensor | None, state: torch.Tensor) -> torch.Tensor:
        """frames [B, T_c, 3, S, S] (oldest first) -> context latents [B, C, N_vis, d]."""
        c = self.cfg.context_blocks
        if not self.encoder.uses_pixels or frames is None:
            return self.encode(None, state)[:, None]
        x = frames[:, -c:]
        b = x.shape[0]
        rep = state[:, None].expand(-1, x.shape[1], -1).flatten(0, 1)
        return self.encode(x.flatten(0, 1), rep).unflatten(0, (b, x.shape[1]))

    def chunk_actions(
        self, actions: torch.Tensor, n_blocks: int, valid: torch.Tensor | None = None
    ) -> torch.Tensor:
        """[B, H, A] -> [B, R, stride * A']: zero-padded or cut to R * stride steps.

        With `predictor.action_validity` every step carries a validity flag (A' = A + 1): 1 for
        a step of the chunk (`valid` [B, H], default all), 0 for padding, so a chunk shorter
        than the horizons reads as "no command known" rather than "hold still".
        """
        steps = n_blocks * self.cfg.stride
        if self.cfg.predictor.action_validity:
            flag = actions.new_ones(actions.shape[:2]) if valid is None else valid.to(actions)
            actions = torch.cat([actions * flag[..., None], flag[..., None]], dim=-1)
        b, h, a = actions.shape
        if h < steps:
            actions = torch.cat([actions, actions.new_zeros(b, steps - h, a)], dim=1)
        return actions[:, :steps].reshape(b, n_blocks, self.cfg.stride * a)

    def _rollout(
        self,
        ctx_z: torch.Tensor,
        state: torch.Tensor,
        goal: torch.Tensor,
        actions: torch.Tensor,
        emb: torch.Tensor,
        readout: tuple[int, ...],
        valid: torch.Tensor | None = None,
        **kw: Any,
    ) -> Rollout:
        return self.predictor.rollout(
            ctx_z,
            state,
            goal,
            self.chunk_actions(actions, max(readout), valid),
            emb,
            readout,
            use_action=self.cfg.action_conditioning,
            use_emb=self.cfg.embodiment_conditioning,
            **kw,
        )

    # ------------------------------------------------------------------------------------
    # training path
    # ------------------------------------------------------------------------------------
    def forward(
        self, batch: dict[str, torch.Tensor], teacher_forcing: float = 0.0
    ) -> dict[str, Any]:
        """Outputs for the losses from a TrainBatch (`data/windows.py`):

        z_hat / z_star [B, n_h, N_vis, d], s_hat / s_star [B, n_h, d_s], logits [M, B, 4]
        (order `HEADS`), features [B, n_h, 3D].
        """
        state = batch["state"]
        frames = batch.get("frames") if self.encoder.uses_pixels else None
        ctx_z = self.encode_context(frames, state)
        s_star = batch["future_state"]  # [B, n_h, d_s]
        b, n_h = s_star.shape[:2]
        if self.encoder.uses_pixels:
            fut = batch["future_frames"]  # [B, n_h, 3, S, S]
            z_star = self.encode(fut.flatten(0, 1), s_star.flatten(0, 1)).unflatten(0, (b, n_h))
        else:
            z_star = self.encode(None, s_star.flatten(0, 1)).unflatten(0, (b, n_h))
        readout = self.readout_blocks(self.cfg.dt)
        targets = {r: (z_star[:, i], s_star[:, i]) for i, r in enumerate(readout)}
        roll = self._rollout(
            ctx_z,
            state,
            batch["goal"],
            batch["actions"],
            batch["emb"],
            readout,
            batch.get("action_mask"),
            targets=targets,
            teacher_forcing=teacher_forcing,
            drop=Drop(active=self.training),
        )
        logits = self.heads(
            roll.features, batch["emb"], self.cfg.embodiment_conditioning, Drop(self.training)
        )
        return {
            "z_hat": roll.z,
            "z_star": z_star.detach(),
            "s_hat": roll.state,
            "s_star": s_star,
            "logits": logits,
            "features": roll.features,
        }

    def forward_candidates(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """Logits [M, B, K, 4] of B recorded candidate sets ("cand_actions" [B, K, H, A]),
        each set rolled out from its own observation (the L_rank training path)."""
        state = batch["state"]
        frames = batch.get("frames") if self.encoder.uses_pixels else None
        ctx_z = self.encode_context(frames, state)  # [B, C, N, d]
        b, k, h = batch["cand_actions"].shape[:3]
        valid = None
        if "cand_steps" in batch:  # a branch cut short by the episode's end
            valid = torch.arange(h, device=state.device) < batch["cand_steps"][..., None]

        def rep(x: torch.Tensor) -> torch.Tensor:  # [B, ...] -> [B*K, ...], set-major
            return x.repeat_interleave(k, dim=0)

        roll = self._rollout(  # one context per set, its K candidates share the history
            ctx_z,
            state,
            batch["goal"],
            batch["cand_actions"].flatten(0, 1),
            rep(batch["emb"]),
            self.readout_blocks(self.cfg.dt),
            None if valid is None else valid.flatten(0, 1),
            drop=Drop(active=self.training),
        )
        logits = self.heads(
            roll.features, rep(batch["emb"]), self.cfg.embodiment_conditioning, Drop(self.training)
        )  # [M, B*K, 4]
        return logits.unflatten(1, (b, k))

    # ------------------------------------------------------------------------------------
    # scoring path (the Scorer protocol)
    # ------------------------------------------------------------------------------------
    def _check_embodiment(self, emb: Any) -> torch.Tensor:
        name = getattr(emb, "name", None)
        if not isinstance(name, str):
            raise InputError("embodiment: expected an Embodiment with a name")
        if (
            self.trained_embodiments
            and name not in self.trained_embodiments
            and not self.allow_unseen_embodiments
        ):
            raise InputError(
                f"embodiment {name!r}: the model was trained on {list(self.trained_embodiments)} "
                "only (set allow_unseen_embodiments for onboarding experiments)"
            )
        e = np.asarray(self.embedder(emb), dtype=np.float32)
        if e.shape != (self.cfg.emb_dim,) or not np.all(np.isfinite(e)):
            raise InputError(
                f"embodiment embedding: expected finite [{self.cfg.emb_dim}], got {e.shape}"
            )
        ref = self.trained_embeddings.get(name)
        if (
            ref is not None
            and not self.allow_unseen_embodiments
            and not np.allclose(e, ref, atol=1e-5)
        ):
            raise InputError(
                f"embodiment {name!r}: its embedding differs from the one the model was trained "
                "with (the spec changed since training); retrain, or set allow_unseen_embodiments"
            )
        return torch.as_tensor(e, device=self.device)[None]

    def _observation_tensors(
        self, obs: Observation
    ) -> tuple[torch.Tensor | None, torch.Tensor, torch.Tensor]:
        """Validated (frames [1, C, 3, S, S] | None, state [1, d_s], goal [1, d_g])."""
        if not isinstance(obs, Observation):
            raise InputError(f"observation: expected Observation, got {type(obs).__name__}")
        obs.validate()
        state = np.asarray(obs.state, dtype=np.float32)
        if state.shape != (self.cfg.state_dim,):
            raise InputError(
                f"observation.state: expected shape ({self.cfg.state_dim},), got {state.shape}"
            )
        if self.cfg.goal_dim:
            if obs.goal is None:
                raise InputError("observation.goal: the model needs a goal vector")
            goal = np.asarray(obs.goal, dtype=np.float32)
            if goal.shape != (self.cfg.goal_dim,):
                raise InputError(
                    f"observation.goal: expected shape ({self.cfg.goal_dim},), got {goal.shape}"
                )
        else:
            goal = np.zeros(0, dtype=np.float32)
        frames = None
        if self.encoder.uses_pixels:
            frames = self._frames(obs.rgb, obs.depth)
        dev = self.device
        st = torch.as_tensor(state, device=dev)[None]
        return frames, st, torch.as_tensor(goal, device=dev)[None]

    def _frames(self, rgb: np.ndarray | None, depth: np.ndarray | None = None) -> torch.Tensor:
        """[1, C, 3 (+1 depth), S, S] in [0, 1] from the observation's last C frames."""
        c = self.cfg.context_blocks
        if rgb is None:
            raise InputError("observation.rgb: the model's encoder needs camera frames")
        if rgb.ndim != 4 or rgb.shape[-1] != 3 or rgb.shape[0] < c:
            raise InputError(f"observation.rgb: expected [>= {c}, H, W, 3], got {rgb.shape}")
        x = rgb[-c:].astype(np.float32)
        if not np.all(np.isfinite(x)):
            raise InputError("observation.rgb: contains NaN or inf")
        if rgb.dtype == np.uint8:
            x = x / 255.0
        elif x.min() < 0 or x.max() > 1:
            raise InputError("observation.rgb: float frames must lie in [0, 1]")
        x = x.transpose(0, 3, 1, 2)
        if self.cfg.encoder.depth:
            from jepa_shield.data.windows import depth_channel

            if depth is None or depth.shape[0] < c or depth.shape[1:] != rgb.shape[1:3]:
                raise InputError(f"observation.depth: the model reads depth: [>= {c}, H, W] needed")
            x = np.concatenate([x, depth_channel(depth[-c:])], axis=1)
        return torch.as_tensor(np.ascontiguousarray(x), device=self.device)[None]

    def _candidates(self, cand: ActionChunks, emb: Any) -> torch.Tensor:
        if not isinstance(cand, ActionChunks):
            raise InputError(f"candidates: expected ActionChunks, got {type(cand).__name__}")
        cand.validate()
        a = np.asarray(cand.actions, dtype=np.float32)
        if a.shape[2] != self.cfg.action_dim:
            raise InputError(f"candidates.actions: expected A={self.cfg.action_dim}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise InputError("candidates.actions: contains NaN or inf")
        emb_dt = getattr(emb, "dt", None)
        if emb_dt is not None and abs(cand.dt - float(emb_dt)) > 1e-9:
            raise InputError(f"candidates.dt={cand.dt} differs from the embodiment's dt={emb_dt}")
        return torch.as_tensor(a, device=self.device)

    @torch.inference_mode()
    def _score_rollout(
        self, obs: Observation, cand: ActionChunks, emb: Any, samples: int
    ) -> tuple[Rollout, torch.Tensor, int]:
        """Validated inputs -> one batched rollout of samples x K candidates, and e_rob."""
        e = self._check_embodiment(emb)
        frames, state, goal = self._observation_tensors(obs)
        actions = self._candidates(cand, emb)  # [K, H, A]
        readout = self.readout_blocks(cand.dt)
        if self.cfg.context_blocks + max(readout) > self.cfg.predictor.max_blocks:
            raise InputError(
                f"candidates.dt={cand.dt}: the horizons {self.cfg.horizons_s} s need "
                f"{max(readout)} predictor blocks, more than the model's positions cover"
            )
        k = actions.shape[0]
        ctx_z = self.encode_context(frames, state)  # [1, C, N, d], one encoder pass
        n = samples * k
        gen = torch.Generator(device=self.device).manual_seed(self.cfg.seed)
        roll = self._rollout(  # one context per MC sample, shared by its K candidates
            ctx_z.expand(samples, -1, -1, -1),
            state.expand(samples, -1),
            goal.expand(samples, -1),
            actions.repeat(samples, 1, 1),  # [S*K, H, A], sample-major
            e.expand(n, -1),
            readout,
            drop=Drop(active=samples > 1, gen=gen, samples=samples),
        )
        return roll, e, k

    @torch.inference_mode()
    def score(self, obs: Observation, cand: ActionChunks, emb: Any) -> RiskEstimate:
        """r_hat per candidate (paper Eq. "heads"); all K in one batched pass. Raises InputError."""
        was_training = self.training
        self.eval()
        try:
            mc = self.cfg.heads.mc_samples
            roll, e, k = self._score_rollout(obs, cand, emb, mc)
            gen = torch.Generator(device=self.device).manual_seed(self.cfg.seed + 1)
            logits = self.heads(
                roll.features,
                e.expand(mc * k, -1),
                self.cfg.embodiment_conditioning,
                Drop(active=mc > 1, gen=gen, samples=mc),
            )  # [M, mc*K, 4]
            probs = self.heads.probabilities(logits).reshape(-1, k, len(HEADS))  # [M*mc, K, 4]
            u = uncertainty(
                probs, roll.z[:, 0].reshape(mc, k, *roll.z.shape[2:]), self.cfg.heads.alpha_latent
            )
        finally:
            self.train(was_training)
        p = probs.mean(dim=0).double().cpu().numpy()  # [K, 4]
        p = np.clip(p, 0.0, 1.0)
        col = {h: p[:, i] for i, h in enumerate(HEADS)}
        return RiskEstimate(
            p_prog=col["prog"],
            p_coll=col["coll"],
            p_stuck=col["stuck"],
            p_fail=col["fail"],
            u=np.maximum(u.double().cpu().numpy(), 0.0),
        )

    @torch.inference_mode()
    def energy(
        self, obs: Observation, cand: ActionChunks, emb: Any, goal_obs: Observation
    ) -> np.ndarray:
        """Goal-latent distance [K] (baseline B7, the V-JEPA 2-AC planning objective).

        Mean L1 distance between the predicted latent at the last horizon and the encoded goal
        observation `goal_obs` (its last frame, or its state for the `state` encoder).
        """
        was_training = self.training
        self.eval()
        try:
            roll, _, _ = self._score_rollout(obs, cand, emb, samples=1)
            frames, state, _ = self._observation_tensors(goal_obs)
            z_goal = self.encode(None if frames is None else frames[:, -1], state)  # [1, N, d]
        finally:
            self.train(was_training)
        d = (roll.z[:, -1] - z_goal).abs().mean(dim=(1, 2))  # [K]
        return d.double().cpu().numpy()

    # ------------------------------------------------------------------------------------
    # calibration hooks and persistence
    # ------------------------------------------------------------------------------------
    def set_temperatures(self, temps: dict[str, float]) -> None:
        """Per-head temperatures (keys from `HEADS`), applied to the logits in `score`."""
        self.heads.set_temperatures(temps)

    def temperatures(self) -> dict[str, float]:
        return self.heads.temperatures()

    def _persisted_state(self) -> dict[str, torch.Tensor]:
        """Everything but HF encoder weights, which stay in their own local directory."""
        keep_encoder = self.cfg.encoder.kind == "jepa-vit"
        return {
            k: v
            for k, v in self.state_dict().items()
            if keep_encoder or not k.startswith("encoder.")
        }

    def save(self, path: str | Path) -> None:
        vit_cfg = None
        if isinstance(self.encoder, JepaViTEncoder):
            vit_cfg = self.encoder.vit.cfg.model_dump()
        payload = {
            "format": CHECKPOINT_FORMAT,
            "config": self.cfg.model_dump(mode="json"),
            "vit_config": vit_cfg,
            "state": self._persisted_state(),
            "trained_embodiments": list(self.trained_embodiments),
            "trained_embeddings": {k: v.tolist() for k, v in self.trained_embeddings.items()},
        }
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        torch.save(payload, path)

    @classmethod
    def load(
        cls, path: str | Path, device: str | None = None, embedder: Embedder | None = None
    ) -> WorldModel:
        payload = torch.load(path, map_location="cpu", weights_only=False)
        if payload.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(
                f"{path}: not a world-model checkpoint (format {payload.get('format')})"
            )
        cfg = WorldModelConfig.model_validate(payload["config"])
        encoder: Encoder | None = None
        if payload.get("vit_config") is not None:
            vit_cfg = EncoderConfig.model_validate(payload["vit_config"])
            encoder = JepaViTEncoder(cfg.encoder, VideoViT(vit_cfg)).freeze()
        model = cls(cfg, encoder, payload["trained_embodiments"], embedder)
        missing, unexpected = model.load_state_dict(payload["state"], strict=False)
        bad = [k for k in missing if not k.startswith("encoder.")] + list(unexpected)
        if bad:
            raise ValueError(f"{path}: checkpoint does not match the configuration: {bad[:5]}")
        model.trained_embeddings = {
            k: np.asarray(v, dtype=np.float32)
            for k, v in payload.get("trained_embeddings", {}).items()
        }
        model.encoder.freeze()
        return model.to(device or cfg.device).eval()


def load_run(run_dir: str | Path, device: str | None = None) -> WorldModel:
    """The trained model of a `jepa-shield train` run (with fitted temperatures if present)."""
    run = Path(run_dir)
    path = run / "model.pt"
    if not path.exists():
        raise FileNotFoundError(f"{run}: no model.pt (is this a training run directory?)")
    model = WorldModel.load(path, device=device)
    temps = run / "temperatures.json"
    if temps.exists():
        model.set_temperatures(json.loads(temps.read_text()))
        log.info("applied temperatures from %s", temps)
    return model
