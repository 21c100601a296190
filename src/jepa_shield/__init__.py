"""jepa-shield: calibrated predictive safety for heterogeneous robots."""

__version__ = "0.1.0"
