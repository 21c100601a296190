"""Level 4 nests the controller's configuration: its defaults are the `level4` preset."""

from __future__ import annotations

import pytest

from jepa_shield.config import ConfigError, load
from jepa_shield.controller import ControllerConfig
from jepa_shield.eval.level4 import Level4Config, level4_controller


def test_level4_runs_the_level4_controller_preset() -> None:
    ctl = Level4Config().controller
    assert ctl == ControllerConfig.preset("level4")
    assert (ctl.k, ctl.h_exec, ctl.scorer_timeout_s, ctl.conformal_threshold) == (16, 2, 5.0, None)
    default = ControllerConfig.preset("default")
    assert default == ControllerConfig() and (default.h_exec, default.scorer_timeout_s) == (1, 0.25)


def test_level4_controller_replaces_only_the_fields_given() -> None:
    ctl = level4_controller(k=4, conformal_threshold=0.3)
    assert (ctl.k, ctl.h_exec, ctl.scorer_timeout_s, ctl.conformal_threshold) == (4, 2, 5.0, 0.3)
    with pytest.raises((TypeError, ValueError)):
        level4_controller(kk=4)


def test_a_nested_controller_loads_from_a_mapping_and_fails_naming_its_field() -> None:
    cfg = load(Level4Config, {"suite": "mw10", "controller": {"k": 4, "h_exec": 2}}, "l4.yaml")
    assert cfg.controller == level4_controller(k=4)  # the rest from the level 4 preset
    with pytest.raises(ConfigError, match=r"controller\.k: .*'lots'"):
        load(Level4Config, {"controller": {"k": "lots"}}, "l4.yaml")
    with pytest.raises(ConfigError, match="unknown controller preset 'fast'"):
        ControllerConfig.preset("fast")
