"""Test-wide settings: one thread and no hub access, whatever the caller's environment says."""

import os

from jepa_shield.sim.rendering import configure_rendering

os.environ["OMP_NUM_THREADS"] = "1"
os.environ["MKL_NUM_THREADS"] = "1"
os.environ["HF_HUB_OFFLINE"] = "1"
os.environ["TRANSFORMERS_OFFLINE"] = "1"
configure_rendering()
