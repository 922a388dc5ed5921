"""Scenario configs from a name, a dict or a JSON file, validated by the Rust core.

Every config ends as the core's full JSON (every field present), checked with the same rules and
messages as the command-line program (`mmdegat trace --config`): a bad field is a `ValueError`
naming it.
"""

from __future__ import annotations

import json
import os
from typing import Any, Mapping, Optional, Union

import numpy as np

from . import _core

Scenario = Union[str, "os.PathLike[str]", Mapping[str, Any]]


def scenario_names() -> list[str]:
    """The names of the built-in scenarios: the paper's four (`k3n100`, `k4n100`, `k5n100`,
    `k4n150`) and the no-fly-zone ones built from k4n100 (`k4n100-wall`, `k4n100-blocks`,
    `k4n100-wide-wall`)."""
    return list(_core.scenario_names())


def load_config(scenario: Scenario = "k4n100", overrides: Optional[Mapping[str, Any]] = None) -> dict:
    """The full, validated scenario config as a dict.

    `scenario` is a built-in name, a path to a JSON config file (missing fields take the
    defaults), or a dict of fields (the same). `overrides` replaces fields after that, e.g.
    `{"image_cells": 16}`. Raises `ValueError` with the core's message on anything invalid.
    """
    if isinstance(scenario, Mapping):
        text = _core.config_json(_dumps(dict(scenario)))
    elif isinstance(scenario, str) and scenario in _core.scenario_names():
        text = _core.scenario_json(scenario)
    elif isinstance(scenario, (str, os.PathLike)):
        path = os.fspath(scenario)
        if not (os.path.exists(path) or path.endswith(".json")):
            raise ValueError(
                f"unknown scenario `{path}`: neither a built-in name "
                f"({', '.join(scenario_names())}) nor a JSON file"
            )
        text = _core.config_file_json(path)
    else:
        raise ValueError(f"scenario must be a name, a path or a dict, not {type(scenario).__name__}")
    config = json.loads(text)
    if overrides:
        config.update(overrides)
        config = json.loads(_core.config_json(_dumps(config)))
    return config


def _dumps(config: dict) -> str:
    """JSON text of a config dict; numpy scalars and arrays become plain numbers and lists, and
    NaN or infinity are refused (JSON has no such numbers)."""

    def plain(value: Any) -> Any:
        if isinstance(value, np.ndarray):
            return value.tolist()
        if isinstance(value, np.generic):
            return value.item()
        raise TypeError(f"a config value of type {type(value).__name__} is not JSON")

    try:
        return json.dumps(config, default=plain, allow_nan=False)
    except ValueError as e:
        raise ValueError(f"config holds a NaN or infinite number ({e})") from None
    except TypeError as e:
        raise ValueError(str(e)) from None
