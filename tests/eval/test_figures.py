"""Figures: each writes a valid, non-trivial PNG; bad input is refused."""

from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from scipy.special import expit

from jepa_shield.calibrate import apply_temperature, fit_temperature, threshold_at_recall
from jepa_shield.eval import figures as fg
from jepa_shield.eval.stats import wilson

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _risk_head(seed: int = 0, n: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    z = rng.normal(-1.5, 1.5, n)
    y = (rng.random(n) < expit(z)).astype(np.int64)
    return 3.0 * z, y  # an over-confident head


def _assert_png(path: Path, min_width: int) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 5_000
    img = imread(path)
    assert img.shape[1] >= min_width and img.shape[0] > 100
    assert img[..., :3].std() > 0.05  # something is drawn, not a blank canvas


def test_reliability_figure(tmp_path):
    logits, y = _risk_head()
    t = fit_temperature(logits, y)
    out = fg.reliability_figure(
        y, expit(logits), apply_temperature(logits, t), tmp_path / "sub" / "rel.png", title="p_coll"
    )
    assert out == tmp_path / "sub" / "rel.png"
    _assert_png(out, 600)


def test_roc_pr_figure(tmp_path):
    logits, y = _risk_head(1)
    p = expit(logits)
    thr = threshold_at_recall(y[:500], p[:500], 0.9)
    _assert_png(fg.roc_pr_figure(y[500:], p[500:], tmp_path / "roc.png", thr, "p_coll"), 600)
    _assert_png(fg.roc_pr_figure(y, p, tmp_path / "roc_noop.png"), 600)
    with pytest.raises(ValueError, match="both classes"):
        fg.roc_pr_figure(np.zeros(4, int), np.linspace(0, 1, 4), tmp_path / "x.png")


def test_rate_bars_figure(tmp_path):
    rates = {
        cfg: {"success": wilson(s, 60), "collision": wilson(c, 60)}
        for cfg, s, c in (("B1", 20, 25), ("B3", 30, 8), ("B4", 33, 15), ("B5", 40, 5))
    }
    rates["B9"] = {"success": wilson(55, 60)}  # a missing metric leaves a gap
    _assert_png(fg.rate_bars_figure(rates, tmp_path / "bars.png", title="level 4"), 400)
    with pytest.raises(ValueError):
        fg.rate_bars_figure({}, tmp_path / "empty.png")


def test_reliability_rejects_bad_probabilities(tmp_path):
    with pytest.raises(ValueError):
        fg.reliability_figure(
            np.array([0, 1]), np.array([0.2, 1.5]), np.array([0.2, 0.5]), tmp_path / "r.png"
        )
