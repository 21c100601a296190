"""The one configuration system: strict types, one error format, one preset lookup."""

from __future__ import annotations

import dataclasses

import pytest
from pydantic import ValidationError

from jepa_shield.collect import CollectConfig
from jepa_shield.config import ConfigError, Strict, config, load, preset
from jepa_shield.controller import ControllerConfig


@config
class _Example:
    k: int = 16
    name: str = "a"


class _Section(Strict):
    k: int = 16


def test_in_code_settings_validate_and_still_behave_like_dataclasses() -> None:
    ex = dataclasses.replace(_Example(), k=4)
    assert (ex.k, dataclasses.asdict(ex)) == (4, {"k": 4, "name": "a"})
    with pytest.raises(ValidationError, match="k"):
        _Example(k="many")  # type: ignore[arg-type]
    with pytest.raises(ValidationError, match="unexpected"):
        _Example(kk=3)  # type: ignore[call-arg]
    with pytest.raises(dataclasses.FrozenInstanceError):
        ex.k = 5  # type: ignore[misc]


@pytest.mark.parametrize("cls", [_Example, _Section, ControllerConfig, CollectConfig])
def test_load_names_the_origin_field_value_and_what_was_expected(cls: type) -> None:
    with pytest.raises(ConfigError) as err:
        load(cls, {"k": "lots"}, origin="run.yaml")
    text = str(err.value)
    assert text.startswith("run.yaml: invalid configuration")
    assert "k: Input should be a valid integer" in text and "(got 'lots')" in text
    with pytest.raises(ConfigError, match="kk"):
        load(cls, {"kk": 1}, origin="run.yaml")


def test_preset_lookup_fails_the_same_way_for_every_class() -> None:
    assert preset({"a": 1}, "a", "thing") == 1
    with pytest.raises(ConfigError, match=r"unknown thing preset 'b'; known: \['a'\]"):
        preset({"a": 1}, "b", "thing")
