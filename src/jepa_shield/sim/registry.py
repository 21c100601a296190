"""Which simulator runs a suite: a registry of adapter families, loaded on first use.

Each family is one adapter module that defines `family(suite) -> SimFamily`; the registry maps
suites to that module by name, so importing it pulls in no simulator. A new simulator adds its
suites to `sim/suite.py` and one line to `ADAPTERS`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from jepa_shield.sim.env import Env
from jepa_shield.sim.suite import LIBERO_SUITES, ROBOSUITE_SUITE_ROBOT, SUITES, EpisodeSpec

# family name -> the adapter module that builds it
ADAPTERS: dict[str, str] = {
    "metaworld": "jepa_shield.sim.metaworld_env",
    "robosuite": "jepa_shield.sim.robosuite_env",
    "libero": "jepa_shield.sim.libero_env",
}


@dataclass(frozen=True)
class SimFamily:
    """Factories for one simulator family; module-level functions, so workers can unpickle them."""

    name: str
    make_env: Callable[[str, dict[str, Any]], Env]  # (task, sim settings) -> env
    episodes: Callable[[str, int, int, str], Sequence[EpisodeSpec]]  # (suite, n, seed, range)
    tasks: Callable[[str], tuple[str, ...]]  # suite -> task names
    robot_type: str  # the embodiment spec the suite's robot uses
    dt: Callable[[dict[str, Any]], float]  # sim settings -> control period, s
    # sim settings -> the same with every default filled in, so that a resumed collection
    # notices a changed default as well as a changed flag.
    resolve: Callable[[dict[str, Any]], dict[str, Any]]


def family_name(suite: str) -> str:
    """The simulator family of a suite (`rs-...` robosuite, `libero-...` LIBERO, the other known
    suites Meta-World)."""
    if suite in ROBOSUITE_SUITE_ROBOT:
        return "robosuite"
    if suite in LIBERO_SUITES:
        return "libero"
    if suite in SUITES:
        return "metaworld"
    raise KeyError(f"unknown suite {suite!r}; known: {sorted(SUITES)}")


def simulator_for(suite: str) -> SimFamily:
    """The factories of the simulator that runs `suite` (imports its adapter module)."""
    module = importlib.import_module(ADAPTERS[family_name(suite)])
    fam: SimFamily = module.family(suite)
    return fam
