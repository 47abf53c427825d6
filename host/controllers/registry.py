"""What a controller is to the rest of canarm: a :class:`ControllerEntry` (its presets and how
to build it), made from a :class:`ControllerSpec` (the built-ins and plugins with presets) or
from a bare factory called as ``NAME(model, **gains)`` (a user's class or function).

The built-ins are :data:`CONTROLLERS`, filled by :func:`register` (host/controllers/__init__.py);
user and installed controllers become entries the same way (host/controllers/plugins.py).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Generic, TypeVar

from host.arm.model import ArmParams
from host.controllers.base import Controller
from host.controllers.guard import location
from host.controllers.overrides import _parse, apply_overrides
from host.errors import CanarmError, ConfigError

__all__ = [
    "CONTROLLERS",
    "ControllerEntry",
    "ControllerSpec",
    "entry_from_factory",
    "entry_from_spec",
    "parse_gain",
    "register",
]

ConfigT = TypeVar("ConfigT")


@dataclass(frozen=True, slots=True)
class ControllerSpec(Generic[ConfigT]):
    """A controller with named gain presets, as a plugin (or canarm itself) declares one.

    ``presets``: name -> config, in order, the first the default; a config is a frozen
    dataclass (``--set`` replaces its fields, parsed to each field's type) or a dict
    (``--set`` replaces its keys the same way). ``factory(config, model)`` returns the
    controller: an object with ``reset()`` and ``step(ref, meas, dt) -> (2,) N·m``
    (:class:`host.controllers.base.Controller`), built against the host's arm ``model``
    (:class:`host.arm.model.ArmParams`). ``name`` is a label for listings: a controller is
    always recorded under the name that selected it.
    """

    name: str
    description: str
    presets: Mapping[str, ConfigT]
    factory: Callable[[ConfigT, ArmParams], Controller]


@dataclass(frozen=True, slots=True)
class ControllerEntry:
    """One controller as the commands see it: a description, its presets (config objects, in
    order, the first its default) and how to build it. ``origin`` says where a controller
    not built in comes from (its file and that file's SHA-256, or its entry point): what a
    resumable study records with its runs; None for a built-in."""

    name: str
    description: str
    presets: Mapping[str, object]
    build: Callable[[str, ArmParams, Mapping[str, Any]], Controller]
    origin: Mapping[str, Any] | None = None
    configure: Callable[[str, Mapping[str, Any]], object] | None = field(default=None, repr=False)
    """How ``--set`` overrides make a config, if not by replacing the preset's fields."""

    @property
    def default_preset(self) -> str:
        return next(iter(self.presets))

    def config(self, preset: str, overrides: Mapping[str, Any]) -> object:
        """The config a run with this preset and these ``--set`` overrides uses (ConfigError
        for an unknown gain or a value that does not parse)."""
        if self.configure is not None:
            return self.configure(preset, overrides)
        return _apply(self.presets[preset], overrides)


_REGISTRY: dict[str, ControllerEntry] = {}
CONTROLLERS: Mapping[str, ControllerEntry] = MappingProxyType(_REGISTRY)
"""Read-only view of the built-ins: name -> entry (``CONTROLLERS[name].presets``)."""

Adopt = Callable[[object], Controller]


def _apply(config: object, overrides: Mapping[str, Any]) -> object:
    """``config`` with ``overrides`` applied: a dataclass's fields or a dict's keys."""
    if not overrides or not isinstance(config, Mapping):
        return apply_overrides(config, overrides)
    out = dict(config)
    for key, raw in overrides.items():
        if key not in out:
            raise ConfigError(
                f"unknown gain {key!r}; this controller has: {', '.join(sorted(map(str, out)))}"
            )
        out[key] = _parse(key, out[key], raw)
    return MappingProxyType(out)


def _guarded(name: str, what: str, call: Callable[[], object]) -> object:
    """``call()``; an exception from a user's code as one ConfigError naming the controller."""
    try:
        return call()
    except CanarmError:
        raise
    except Exception as exc:
        text = " ".join(str(exc).split())
        raise ConfigError(
            f"controller {name!r}: {what} raised {type(exc).__name__}: {text}{location(exc)}"
        ) from None


def entry_from_spec(
    name: str,
    spec: ControllerSpec[Any],
    origin: Mapping[str, Any] | None = None,
    adopt: Adopt | None = None,
) -> ControllerEntry:
    """The entry of a :class:`ControllerSpec`, under ``name``. ``adopt`` checks and names
    what a user's factory returned (host/controllers/plugins.py); None (the built-ins):
    the factory's controller as it is."""
    if not spec.presets:
        raise ConfigError(f"controller {name!r} needs at least one preset")
    presets = MappingProxyType(dict(spec.presets))
    factory = spec.factory

    def configure(preset: str, overrides: Mapping[str, Any]) -> object:
        return _apply(presets[preset], overrides)

    if adopt is None:

        def build(preset: str, model: ArmParams, overrides: Mapping[str, Any]) -> Controller:
            return factory(configure(preset, overrides), model)

    else:
        check = adopt

        def build(preset: str, model: ArmParams, overrides: Mapping[str, Any]) -> Controller:
            config = configure(preset, overrides)
            made = _guarded(name, f"{preset!r} preset's factory", lambda: factory(config, model))
            return check(made)

    return ControllerEntry(name, spec.description, presets, build, origin)


_INT = re.compile(r"[+-]?\d+")
_BOOLS = {"true": True, "yes": True, "on": True, "false": False, "no": False, "off": False}


def parse_gain(raw: Any) -> Any:
    """A ``--set`` value for a factory's keyword argument: a bool (true/false, yes/no,
    on/off), an int, a float, a tuple of floats (``20,10``), else the text as given."""
    if not isinstance(raw, str):
        return raw
    text = raw.strip()
    if text.lower() in _BOOLS:
        return _BOOLS[text.lower()]
    if _INT.fullmatch(text):
        return int(text)
    try:
        return float(text)
    except ValueError:
        pass
    if "," in text:
        try:
            return tuple(float(part) for part in text.split(","))
        except ValueError:
            pass
    return raw


def entry_from_factory(
    name: str,
    factory: Callable[..., object],
    description: str,
    adopt: Adopt,
    origin: Mapping[str, Any] | None = None,
) -> ControllerEntry:
    """The entry of a class or function called as ``factory(model, **gains)``: one preset,
    ``default`` (no gains), and each ``--set NAME=VALUE`` a keyword argument
    (:func:`parse_gain`)."""
    presets: Mapping[str, object] = MappingProxyType({"default": MappingProxyType({})})
    label = getattr(factory, "__qualname__", repr(factory))

    def configure(preset: str, overrides: Mapping[str, Any]) -> object:
        return MappingProxyType({key: parse_gain(raw) for key, raw in overrides.items()})

    def build(preset: str, model: ArmParams, overrides: Mapping[str, Any]) -> Controller:
        gains = dict(configure(preset, overrides))  # type: ignore[call-overload]
        args = "".join(f", {k}={v!r}" for k, v in gains.items())
        made = _guarded(name, f"{label}(model{args})", lambda: factory(model, **gains))
        return adopt(made)

    return ControllerEntry(name, description, presets, build, origin, configure)


def register(
    name: str,
    description: str,
    presets: Mapping[str, ConfigT],
    factory: Callable[[ConfigT, ArmParams], Controller],
) -> None:
    """Add a built-in controller (called at import time by host/controllers/__init__.py)."""
    if name in _REGISTRY:
        raise ValueError(f"controller {name!r} is already registered")
    if not presets:
        raise ValueError(f"controller {name!r} needs at least one preset")
    _REGISTRY[name] = entry_from_spec(name, ControllerSpec(name, description, presets, factory))
