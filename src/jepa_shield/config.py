"""One configuration system: typed, strict, loadable from YAML, with named presets.

Two forms share one validator and one error format (field, value, what was expected):

* `Strict`, a frozen pydantic model, for the sections of YAML files (world model, training,
  embodiment specs);
* `@config`, a frozen pydantic dataclass, for the settings objects built in code (controller,
  shield, fallback, proposers, simulators, collection, evaluation): `dataclasses.replace` and
  `asdict` work as on any dataclass, and a wrong type or an unknown field fails at construction.

`load(cls, data, origin)` builds either form from a mapping (a YAML section) and raises
`ConfigError`; `preset(presets, name, what)` is the one way a named preset is looked up.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar, cast, dataclass_transform

import pydantic
import yaml
from pydantic import BaseModel, ConfigDict, TypeAdapter, ValidationError

T = TypeVar("T")

# The candidate horizon (s) that collection's candidate sets, level 4 and the closed-loop study
# share, so that a world model is trained on candidates as long as the ones it scores
# (docs/evaluation.md, "One candidate horizon").
CANDIDATE_HORIZON_S = 1.0


class ConfigError(ValueError):
    """A malformed configuration, configuration file or preset name."""


class Strict(BaseModel):
    """Base of the YAML-loaded configuration models: unknown fields are errors, values frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True)


_DATACLASS_CONFIG = ConfigDict(extra="forbid", arbitrary_types_allowed=True)


@dataclass_transform(frozen_default=True, field_specifiers=(dataclasses.field, pydantic.Field))
def config(cls: type[T]) -> type[T]:
    """A frozen, validated settings dataclass (unknown fields and wrong types fail at once)."""
    return cast(type[T], pydantic.dataclasses.dataclass(frozen=True, config=_DATACLASS_CONFIG)(cls))


def format_validation_error(e: ValidationError, origin: str, what: str = "configuration") -> str:
    lines = [
        f"  {'.'.join(str(p) for p in err['loc'])}: {err['msg']} (got {err.get('input')!r})"
        for err in e.errors()
    ]
    return f"{origin}: invalid {what}\n" + "\n".join(lines)


def load(cls: type[T], data: Mapping[str, Any], origin: str = "<dict>") -> T:
    """`cls` (a `Strict` model or a `@config` dataclass) from a mapping, or a ConfigError."""
    try:
        out: T = TypeAdapter(cls).validate_python(dict(data))
        return out
    except ValidationError as e:
        raise ConfigError(format_validation_error(e, origin)) from e


def preset(presets: Mapping[str, T], name: str, what: str) -> T:
    """The preset `name` of a configuration class (`what` names it in the error)."""
    if name not in presets:
        raise ConfigError(f"unknown {what} preset {name!r}; known: {sorted(presets)}")
    return presets[name]


def read_yaml(path: str | Path, preset_dir: Path | None = None) -> dict[str, Any]:
    """A YAML file as a mapping; a bare name (no suffix) is a preset file in `preset_dir`."""
    p = Path(path)
    if not p.suffix and preset_dir is not None:
        p = preset_dir / f"{path}.yaml"
    if not p.exists():
        raise ConfigError(f"configuration not found: {p}")
    data = yaml.safe_load(p.read_text())
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: expected a mapping at top level")
    return data
