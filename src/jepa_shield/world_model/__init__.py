"""The action-conditioned JEPA world model: frozen encoder E, block-causal AdaLN predictor F,
risk heads R with uncertainty u (paper Sec. "Action-Conditioned JEPA", "Risk and Progress
Prediction", "Uncertainty Calibration").

Imports torch: the shield never imports this package.
"""

from jepa_shield.config import ConfigError
from jepa_shield.world_model.config import (
    HEADS,
    RISK_HEADS,
    EncoderConfig,
    HeadConfig,
    PredictorConfig,
    WorldModelConfig,
    model_preset,
)
from jepa_shield.world_model.model import WorldModel, load_run

__all__ = [
    "HEADS",
    "RISK_HEADS",
    "ConfigError",
    "EncoderConfig",
    "HeadConfig",
    "PredictorConfig",
    "WorldModel",
    "WorldModelConfig",
    "load_run",
    "model_preset",
]
