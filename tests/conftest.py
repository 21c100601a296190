"""Test-wide settings: one thread and no hub access, whatever the caller's environment says."""

import os

from jepa_shield.sim.rendering import configure_rendering

os.environ["OMP_NUM_THREADS"] = "1"
os.environ["MKL_NUM_THREADS"] = "1"
os.environ["HF_HUB_OFFLINE"] = "1"
os.environ["TRANSFORMERS_OFFLINE"] = "1"
configure_rendering()


def pytest_addoption(parser):
    group = parser.getgroup("dominance", "the chunked slow dominance run (tests/test_dominance.py)")
    group.addoption("--dominance-chunk", default="0",
                    help="chunk id, or 'next': the lowest id not yet in --dominance-ledger")
    group.addoption("--dominance-examples", type=int, default=100_000, help="examples in the chunk")
    group.addoption("--dominance-ledger", default=None,
                    help="JSON ledger the finished chunk is appended to")
