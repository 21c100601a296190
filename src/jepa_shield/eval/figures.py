"""Evaluation figures as PNG files (paper Figs. "Reliability diagram", "ROC and precision-recall",
and the level 4 success/collision chart).

Figures are built on ``matplotlib.figure.Figure`` with the Agg canvas directly, never through
pyplot, so no global figure state or interactive backend is touched.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter
from sklearn.metrics import precision_recall_curve, roc_curve

from jepa_shield.calibrate.metrics import (
    DEFAULT_BINS,
    BinStrategy,
    auprc,
    auroc,
    binary_rates,
    brier,
    check_binary,
    reliability_data,
)
from jepa_shield.eval.stats import RateCI

BEFORE_COLOUR = "#c0392b"
AFTER_COLOUR = "#2c6fbb"
HIST_BINS = 20  # the confidence histogram uses equal-width bins whatever the ECE binning


@dataclass(frozen=True)
class FigureStyle:
    dpi: int = 120
    panel_width_in: float = 4.2
    panel_height_in: float = 4.2


def _save(fig: Figure, path: str | Path, dpi: int) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(out, format="png", dpi=dpi, bbox_inches="tight")
    return out


def _reliability_panel(
    ax: Axes, hist_ax: Axes, y: np.ndarray, p: np.ndarray, label: str, colour: str,
    n_bins: int, strategy: BinStrategy,
) -> None:  # fmt: skip
    rd = reliability_data(y, p, n_bins, strategy)
    full = rd.count > 0
    ax.plot([0, 1], [0, 1], color="0.5", lw=1, ls="--", label="perfect calibration")
    ax.plot(rd.confidence[full], rd.accuracy[full], "o-", color=colour, ms=4, label=label)
    ax.vlines(rd.confidence[full], rd.confidence[full], rd.accuracy[full], color=colour, alpha=0.35)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_ylabel("observed frequency")
    ax.set_title(f"{label}\nECE={rd.ece:.3f}  Brier={brier(y, p):.3f}", fontsize=9)
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    hist_ax.hist(p, bins=np.linspace(0, 1, HIST_BINS + 1).tolist(), color=colour, alpha=0.8)
    hist_ax.set_yscale("log")
    hist_ax.yaxis.set_minor_formatter(NullFormatter())  # minor log labels crowd the short axis
    hist_ax.set_xlim(0, 1)
    hist_ax.set_xlabel("predicted probability")
    hist_ax.set_ylabel("count")
    hist_ax.grid(alpha=0.3)


def reliability_figure(
    y: np.ndarray,
    p_before: np.ndarray,
    p_after: np.ndarray,
    path: str | Path,
    n_bins: int = DEFAULT_BINS,
    strategy: BinStrategy = "mass",
    title: str = "",
    style: FigureStyle | None = None,
) -> Path:
    """Reliability diagram over a confidence histogram, before and after temperature scaling.

    y [n] binary outcomes, p_before / p_after [n] probabilities. Points are the ECE bins
    (``calibrate.metrics`` rule); the histogram below uses 20 equal-width bins, log count axis.
    """
    st = style or FigureStyle()
    y_, pb = check_binary(y, p_before)
    _, pa = check_binary(y, p_after)
    fig = Figure(figsize=(2 * st.panel_width_in, 1.45 * st.panel_height_in))
    grid = fig.add_gridspec(2, 2, height_ratios=(3, 1), hspace=0.08, wspace=0.28)
    hist_axes: list[Axes] = []  # shared count axis, so the two histograms compare directly
    for col, (p, label, colour) in enumerate(
        (
            (pb, "before temperature scaling", BEFORE_COLOUR),
            (pa, "after temperature scaling", AFTER_COLOUR),
        )
    ):
        ax = fig.add_subplot(grid[0, col])
        hist_ax = fig.add_subplot(
            grid[1, col], sharex=ax, sharey=hist_axes[0] if hist_axes else None
        )
        hist_axes.append(hist_ax)
        ax.tick_params(labelbottom=False)
        _reliability_panel(ax, hist_ax, y_, p, label, colour, n_bins, strategy)
    bins = f"{n_bins} equal-{'mass' if strategy == 'mass' else 'width'} bins, n={y_.size}"
    fig.suptitle(f"{title}  ({bins})" if title else bins, fontsize=10)
    return _save(fig, path, st.dpi)


def roc_pr_figure(
    y: np.ndarray,
    p: np.ndarray,
    path: str | Path,
    threshold: float | None = None,
    title: str = "",
    style: FigureStyle | None = None,
) -> Path:
    """ROC and precision-recall curves side by side, the operating point (flag p >= threshold,
    e.g. chosen by ``threshold_at_recall`` on validation) marked on both. Needs both classes."""
    st = style or FigureStyle()
    y_, p_ = check_binary(y, p)
    if y_.min() == y_.max():
        raise ValueError("roc_pr_figure needs both classes in y")
    fig = Figure(figsize=(2 * st.panel_width_in, st.panel_height_in))
    roc_ax, pr_ax = fig.subplots(1, 2)
    fpr, tpr, _ = roc_curve(y_, p_)
    roc_ax.plot(fpr, tpr, color=AFTER_COLOUR, label=f"AUROC={auroc(y_, p_):.3f}")
    roc_ax.plot([0, 1], [0, 1], color="0.5", lw=1, ls="--", label="chance")
    prec, rec, _ = precision_recall_curve(y_, p_)
    pr_ax.step(rec, prec, where="post", color=AFTER_COLOUR, label=f"AUPRC={auprc(y_, p_):.3f}")
    prevalence = float(y_.mean())
    pr_ax.axhline(prevalence, color="0.5", lw=1, ls="--", label=f"prevalence={prevalence:.3f}")
    if threshold is not None:
        r = binary_rates(y_, p_, threshold)
        op_fpr = r.fp / (r.fp + r.tn) if r.fp + r.tn else 0.0
        op = f"operating point: threshold={threshold:.3g}, FNR={r.fnr:.3f}"
        roc_ax.plot([op_fpr], [r.recall], "o", color=BEFORE_COLOUR, ms=8, label=op)
        if not np.isnan(r.precision):
            pr_ax.plot([r.recall], [r.precision], "o", color=BEFORE_COLOUR, ms=8, label=op)
    roc_ax.set(
        xlabel="false-positive rate",
        ylabel="true-positive rate (recall)",
        xlim=(0, 1),
        ylim=(0, 1.02),
    )
    pr_ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1), ylim=(0, 1.02))
    for ax, name in ((roc_ax, "ROC"), (pr_ax, "precision-recall")):
        ax.set_title(name, fontsize=10)
        ax.legend(loc="lower right" if ax is roc_ax else "upper right", fontsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{title}  (n={y_.size})" if title else f"n={y_.size}", fontsize=10)
    fig.tight_layout()
    return _save(fig, path, st.dpi)


def rate_bars_figure(
    rates: Mapping[str, Mapping[str, RateCI]],
    path: str | Path,
    metrics: Sequence[str] | None = None,
    title: str = "",
    style: FigureStyle | None = None,
) -> Path:
    """Grouped bars of rates with their (Wilson) intervals: ``rates[config][metric] -> RateCI``.

    Configurations on the x axis in the mapping's order; one bar colour per metric (e.g.
    "success", "collision"). A configuration missing a metric leaves a gap.
    """
    st = style or FigureStyle()
    if not rates:
        raise ValueError("rate_bars_figure needs at least one configuration")
    configs = list(rates)
    names = (
        list(metrics)
        if metrics is not None
        else list(dict.fromkeys(m for c in rates.values() for m in c))
    )
    width = 0.8 / max(len(names), 1)
    x = np.arange(len(configs))
    fig = Figure(figsize=(max(st.panel_width_in, 0.9 * len(configs) + 1.5), st.panel_height_in))
    ax = fig.subplots()
    colours = [AFTER_COLOUR, BEFORE_COLOUR, "#27ae60", "#8e44ad", "#f39c12"]
    for j, name in enumerate(names):
        cis = [rates[c].get(name) for c in configs]
        present = np.array([ci is not None for ci in cis])
        vals = np.array([ci.rate if ci else np.nan for ci in cis])
        # Clipped at 0: at k = n (or 0) the interval's bound equals the rate up to rounding.
        lo = np.array([max(0.0, ci.rate - ci.low) if ci else 0.0 for ci in cis])
        hi = np.array([max(0.0, ci.high - ci.rate) if ci else 0.0 for ci in cis])
        xs = x - 0.4 + width * (j + 0.5)
        ax.bar(xs[present], vals[present], width, color=colours[j % len(colours)], label=name)
        ax.errorbar(xs[present], vals[present], yerr=np.stack([lo, hi])[:, present], fmt="none",
                    ecolor="black", capsize=3, lw=1)  # fmt: skip
    ax.set_xticks(x, configs)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("rate (95% Wilson interval)")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    n_eps = sorted({ci.n for c in rates.values() for ci in c.values()})
    n_text = f"n={n_eps[0]}" if len(n_eps) == 1 else f"n={n_eps[0]}..{n_eps[-1]}"
    ax.set_title(f"{title}  ({n_text} per bar)" if title else f"{n_text} per bar", fontsize=10)
    fig.tight_layout()
    return _save(fig, path, st.dpi)
