"""Calibration of the risk heads: metrics, temperature scaling, conformal rejection.

See ``metrics`` for the exact conventions (flag when p >= threshold, ECE bin-edge rule, what is
returned on degenerate input).
"""

from jepa_shield.calibrate.conformal import (
    ConformalRejector,
    conformal_threshold,
    marginal_rank,
    pac_rank,
    pac_threshold,
)
from jepa_shield.calibrate.metrics import (
    BinaryRates,
    CorrelationResult,
    PredictionMetrics,
    ReliabilityData,
    UndefinedMetricWarning,
    auprc,
    auroc,
    bin_edges,
    binary_rates,
    brier,
    ece,
    f1,
    fnr,
    nll,
    precision,
    prediction_metrics,
    recall,
    reliability_data,
    threshold_at_recall,
    uncertainty_error_correlation,
)
from jepa_shield.calibrate.temperature import (
    TemperatureConfig,
    apply_temperature,
    fit_temperature,
    fit_temperatures,
    logit,
    scaled_nll,
)

__all__ = [
    "BinaryRates",
    "ConformalRejector",
    "CorrelationResult",
    "PredictionMetrics",
    "ReliabilityData",
    "TemperatureConfig",
    "UndefinedMetricWarning",
    "apply_temperature",
    "auprc",
    "auroc",
    "bin_edges",
    "binary_rates",
    "brier",
    "conformal_threshold",
    "ece",
    "f1",
    "fit_temperature",
    "fit_temperatures",
    "fnr",
    "logit",
    "marginal_rank",
    "nll",
    "pac_rank",
    "pac_threshold",
    "precision",
    "prediction_metrics",
    "recall",
    "reliability_data",
    "scaled_nll",
    "threshold_at_recall",
    "uncertainty_error_correlation",
]
