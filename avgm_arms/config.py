"""Config loading and validation shared by every task and learner.

Configs are YAML files validated by pydantic models (``extra="forbid"``). Errors are raised as
:class:`ConfigError` with the dotted field name and, for unknown keys, the list of valid ones, so the
CLI can print one line and exit with status 2.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

import pydantic
import yaml

M = TypeVar("M", bound=pydantic.BaseModel)


class ConfigError(ValueError):
    """A config file, key or value is wrong; the message names the field."""


class StrictModel(pydantic.BaseModel):
    """Base for config models: unknown keys are errors, assignments are validated."""

    model_config = pydantic.ConfigDict(extra="forbid", validate_assignment=True, frozen=False)


def validate(model_cls: type[M], data: dict[str, Any], prefix: str = "") -> M:
    """Build ``model_cls`` from ``data``; raise :class:`ConfigError` naming the bad field."""
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'config'}: expected a mapping, got {type(data).__name__}")
    _check_keys(model_cls, data, prefix)
    try:
        return model_cls.model_validate(data)
    except pydantic.ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        if not loc:  # a check across fields: its message names the fields
            raise ConfigError(f"{prefix.rstrip('.') or 'config'}: {msg}") from None
        raise ConfigError(f"{prefix}{loc}: {msg} (got {err.get('input')!r})") from None


def _check_keys(model_cls: type[pydantic.BaseModel], data: dict[str, Any], prefix: str) -> None:
    fields = model_cls.model_fields
    for key, value in data.items():
        if key not in fields:
            raise ConfigError(
                f"unknown config key '{prefix}{key}'; valid keys: {', '.join(sorted(fields))}"
            )
        sub = fields[key].annotation
        if isinstance(value, dict) and isinstance(sub, type) and issubclass(sub, pydantic.BaseModel):
            _check_keys(sub, value, f"{prefix}{key}.")


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping; a missing or malformed file is a :class:`ConfigError`."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc.__class__.__name__})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data


def parse_overrides(pairs: list[str]) -> dict[str, Any]:
    """Turn ``["algo=qmix", "env.n_arms=3"]`` into a nested dict; values are parsed as YAML scalars."""
    out: dict[str, Any] = {}
    for pair in pairs:
        if "=" not in pair:
            raise ConfigError(f"override '{pair}' is not of the form key=value")
        key, raw = pair.split("=", 1)
        try:
            value = yaml.safe_load(raw) if raw != "" else ""
        except yaml.YAMLError:
            value = raw
        node = out
        parts = key.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override '{pair}' conflicts with another override")
        node[parts[-1]] = value
    return out


def deep_merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    """Return ``base`` with ``update`` merged in recursively (neither input is modified)."""
    out = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = value
    return out
