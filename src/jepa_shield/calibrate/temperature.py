"""Temperature scaling of a risk logit (paper "Uncertainty Calibration", mechanism (i)).

p_cal = sigmoid(z / T) with one scalar T > 0 per head, fitted by minimising the binary
negative log-likelihood on the calibration split. Dividing by a positive constant is strictly
monotone, so the ranking of candidates (and every AUROC/AUPRC) is unchanged; only the numerical
value of the probability moves.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.special import expit

from jepa_shield.config import config

log = logging.getLogger(__name__)


@config
class TemperatureConfig:
    """Search interval for T (the optimiser works on log T, bounded)."""

    t_min: float = 0.05
    t_max: float = 20.0
    xatol: float = 1e-6  # tolerance on log T


def logit(p: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """log(p / (1 - p)), probabilities clipped to [eps, 1 - eps] so that 0 and 1 stay finite."""
    q = np.clip(np.asarray(p, dtype=np.float64), eps, 1.0 - eps)
    return np.log(q) - np.log1p(-q)


def scaled_nll(logits: np.ndarray, y: np.ndarray, temperature: float) -> float:
    """Mean NLL of sigmoid(logits / T): softplus(z) - y z, computed stably."""
    z = np.asarray(logits, dtype=np.float64) / temperature
    return float(np.mean(np.logaddexp(0.0, z) - np.asarray(y, dtype=np.float64) * z))


def _check(logits: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    z = np.asarray(logits, dtype=np.float64)
    y_ = np.asarray(y, dtype=np.float64)
    if z.ndim != 1 or z.shape != y_.shape or z.size == 0:
        raise ValueError(
            f"logits and y must be non-empty 1-D of equal length, got {z.shape}, {y_.shape}"
        )
    if not np.all(np.isfinite(z)):
        raise ValueError("logits contain nan or inf")
    if not np.all((y_ == 0.0) | (y_ == 1.0)):
        raise ValueError("y must contain only 0/1")
    if y_.min() == y_.max():
        # With one class the NLL keeps falling as T -> 0 or infinity: no finite optimum exists.
        raise ValueError("fit_temperature needs both classes in the calibration split")
    return z, y_


def fit_temperature(
    logits: np.ndarray, y: np.ndarray, config: TemperatureConfig | None = None
) -> float:
    """T = argmin_T NLL(sigmoid(logits / T), y) over [t_min, t_max]; logits [n], y [n] in {0, 1}.

    Raises ``ValueError`` on malformed input or a single-class split. An optimum at an interval
    end is logged as a warning (the logits carry almost no signal, or are far too soft/sharp).
    """
    cfg = config or TemperatureConfig()
    z, y_ = _check(logits, y)
    res = minimize_scalar(
        lambda log_t: scaled_nll(z, y_, math.exp(log_t)),
        bounds=(math.log(cfg.t_min), math.log(cfg.t_max)),
        method="bounded",
        options={"xatol": cfg.xatol},
    )
    t = float(math.exp(res.x))
    if min(t / cfg.t_min, cfg.t_max / t) < 1.0 + 1e-3:
        log.warning(
            "fitted temperature %.4g sits at the search bound [%g, %g]", t, cfg.t_min, cfg.t_max
        )
    return t


def apply_temperature(logits: np.ndarray, temperature: float) -> np.ndarray:
    """Calibrated probabilities sigmoid(logits / T) [n]."""
    if not temperature > 0.0 or not math.isfinite(temperature):
        raise ValueError(f"temperature must be finite and > 0, got {temperature}")
    return np.asarray(expit(np.asarray(logits, dtype=np.float64) / temperature))


def fit_temperatures(
    logits: Mapping[str, np.ndarray],
    labels: Mapping[str, np.ndarray],
    config: TemperatureConfig | None = None,
) -> dict[str, float]:
    """One temperature per risk head (e.g. "coll", "stuck", "fail"), for ``set_temperatures``."""
    missing = set(logits) ^ set(labels)
    if missing:
        raise ValueError(f"logits and labels name different heads: {sorted(missing)}")
    return {head: fit_temperature(logits[head], labels[head], config) for head in logits}


def ensemble_probability(logits: np.ndarray, temperature: float) -> np.ndarray:
    """Mean over ensemble members of sigmoid(logits / T): logits [n, M] -> [n].

    This is how the world model turns its M head logits into one probability at score time, so a
    temperature fitted through it is the one the deployed model applies.
    """
    if not temperature > 0.0 or not math.isfinite(temperature):
        raise ValueError(f"temperature must be finite and > 0, got {temperature}")
    return np.asarray(expit(np.asarray(logits, dtype=np.float64) / temperature).mean(axis=1))


def fit_ensemble_temperature(
    logits: np.ndarray, y: np.ndarray, config: TemperatureConfig | None = None
) -> float:
    """T = argmin_T NLL(mean_m sigmoid(l_m / T), y); logits [n, M].
    One member = `fit_temperature`."""
    cfg = config or TemperatureConfig()
    z = np.asarray(logits, dtype=np.float64)
    if z.ndim != 2:
        raise ValueError(f"ensemble logits must be [n, M], got {z.shape}")
    _check(z[:, 0], y)
    y_ = np.asarray(y, dtype=np.float64)

    def nll(log_t: float) -> float:
        p = np.clip(ensemble_probability(z, math.exp(log_t)), 1e-12, 1 - 1e-12)
        return float(-np.mean(y_ * np.log(p) + (1 - y_) * np.log1p(-p)))

    res = minimize_scalar(
        nll, bounds=(math.log(cfg.t_min), math.log(cfg.t_max)), method="bounded",
        options={"xatol": cfg.xatol},
    )  # fmt: skip
    return float(math.exp(res.x))
