"""Gain overrides by name: ``--set kv_per_s=20`` on the CLI, grids in the tuning script,
``gain.*`` parameters of sweeps and of preset files (``canarm tune``'s ``chosen.toml``).

A value is parsed against the type of the config field it replaces: numbers, booleans
(true/false), strings, and pairs (``20`` sets both joints, ``20,10`` each). Unknown fields and
unparseable values are ConfigErrors naming the field.
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from host.errors import ConfigError

__all__ = [
    "PresetFile",
    "apply_overrides",
    "gain_overrides",
    "load_preset_file",
    "parse_assignments",
]

C = TypeVar("C")


def _parse(field: str, current: Any, raw: Any) -> Any:
    if not isinstance(raw, str):
        if isinstance(current, tuple) and isinstance(raw, int | float):
            return tuple(float(raw) for _ in current)
        return raw
    text = raw.strip()
    try:
        if isinstance(current, bool):
            if text.lower() not in ("true", "false", "1", "0", "yes", "no", "on", "off"):
                raise ValueError(text)
            return text.lower() in ("true", "1", "yes", "on")
        if isinstance(current, tuple):
            parts = [float(p) for p in text.split(",")]
            if len(parts) == 1:
                parts = parts * len(current)
            if len(parts) != len(current):
                raise ValueError(text)
            return tuple(parts)
        if isinstance(current, int):
            return int(text)
        if isinstance(current, float):
            return float(text)
        return text
    except ValueError:
        kind = type(current).__name__
        raise ConfigError(
            f"cannot set {field} = {raw!r}: expected a {kind} like {current!r}"
        ) from None


def apply_overrides(config: C, overrides: Mapping[str, Any]) -> C:
    """``config`` (a frozen dataclass) with the named fields replaced, parsed and validated."""
    if not overrides:
        return config
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        raise ConfigError("this controller's gains cannot be overridden")
    fields = {f.name for f in dataclasses.fields(config)}
    changes = {}
    for key, raw in overrides.items():
        if key not in fields:
            raise ConfigError(
                f"unknown gain {key!r}; this controller has: {', '.join(sorted(fields))}"
            )
        changes[key] = _parse(key, getattr(config, key), raw)
    return dataclasses.replace(config, **changes)  # __post_init__ validates


def parse_assignments(items: tuple[str, ...] | list[str]) -> dict[str, str]:
    """``["kv_per_s=20", "reducer=km"]`` -> a dict; ConfigError on a missing '='."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set expects NAME=VALUE, got {item!r}")
        out[key.strip()] = value
    return out


def gain_overrides(params: Mapping[str, Any]) -> dict[str, str]:
    """The ``gain.*`` entries of ``params`` as ``--set`` style overrides."""
    out: dict[str, str] = {}
    for name, value in params.items():
        if name.startswith("gain."):
            if isinstance(value, bool):
                text = "true" if value else "false"
            elif isinstance(value, list):
                text = ",".join(str(v) for v in value)
            elif isinstance(value, float):
                text = repr(value)
            else:
                text = str(value)
            out[name.removeprefix("gain.")] = text
    return out


@dataclasses.dataclass(frozen=True, slots=True)
class PresetFile:
    """A controller's preset with gain overrides, from a TOML file: its ``[fixed]`` table's
    ``controller``, ``preset`` and ``gain.<field>`` entries (a one-run sweep spec, as
    ``canarm tune`` writes its chosen point)."""

    controller: str
    preset: str
    overrides: dict[str, str]


def load_preset_file(path: Path) -> PresetFile:
    """The preset file at ``path``; ConfigError (one line) if it cannot be read or is none."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"preset file {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"preset file {path}: not TOML: {exc}") from None
    fixed = data.get("fixed")
    controller = fixed.get("controller") if isinstance(fixed, dict) else None
    preset = fixed.get("preset") if isinstance(fixed, dict) else None
    if not isinstance(controller, str) or not isinstance(preset, str):
        raise ConfigError(
            f"preset file {path}: needs [fixed] controller and preset (as canarm tune's "
            "chosen.toml has)"
        )
    assert isinstance(fixed, dict)
    return PresetFile(controller, preset, gain_overrides(fixed))
