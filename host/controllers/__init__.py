"""Controller registry: every controller by name, each with its named gain presets.

>>> from host.arm.model import ROD
>>> ctl = make_controller("ctpd", "default", ROD.scaled(0.9))

To add a controller, write its module (a frozen config dataclass, a ``PRESETS`` dict of
configs, and a class built as ``Cls(config, model)`` that satisfies
:class:`~host.controllers.base.Controller`), then add one :func:`register` line below.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, TypeVar

from host.arm.model import ArmParams
from host.controllers import at2fsmc, computed_torque, fpid, nns_smc, smc
from host.controllers.base import Controller, JointState, Reference
from host.controllers.overrides import apply_overrides
from host.errors import ConfigError

__all__ = [
    "Controller",
    "JointState",
    "Reference",
    "ControllerEntry",
    "CONTROLLERS",
    "register",
    "make_controller",
    "describe",
]

ConfigT = TypeVar("ConfigT")


@dataclass(frozen=True, slots=True)
class ControllerEntry:
    """One registered controller: a description, its presets (config objects, in order, the
    first being its default) and how to build it."""

    name: str
    description: str
    presets: Mapping[str, object]
    build: Callable[[str, ArmParams, Mapping[str, Any]], Controller]

    @property
    def default_preset(self) -> str:
        return next(iter(self.presets))


_REGISTRY: dict[str, ControllerEntry] = {}
CONTROLLERS: Mapping[str, ControllerEntry] = MappingProxyType(_REGISTRY)
"""Read-only view: controller name -> entry (``CONTROLLERS[name].presets`` lists presets)."""


def register(
    name: str,
    description: str,
    presets: Mapping[str, ConfigT],
    factory: Callable[[ConfigT, ArmParams], Controller],
) -> None:
    """Add a controller to the registry (called at import time by this module)."""
    if name in _REGISTRY:
        raise ValueError(f"controller {name!r} is already registered")
    if not presets:
        raise ValueError(f"controller {name!r} needs at least one preset")
    frozen = MappingProxyType(dict(presets))

    def build(preset: str, model: ArmParams, overrides: Mapping[str, Any]) -> Controller:
        return factory(apply_overrides(frozen[preset], overrides), model)

    _REGISTRY[name] = ControllerEntry(name, description, frozen, build)


def make_controller(
    name: str, preset: str, model: ArmParams, overrides: Mapping[str, Any] | None = None
) -> Controller:
    """A fresh controller ``name`` with gains ``preset``, using ``model`` for its model terms.

    ``overrides`` replaces config fields by name (see :mod:`host.controllers.overrides`).
    Raises ConfigError listing the valid names (or that controller's presets).
    """
    entry = _REGISTRY.get(name)
    if entry is None:
        known = ", ".join(_REGISTRY)
        raise ConfigError(f"unknown controller {name!r}; known controllers: {known}")
    if preset not in entry.presets:
        known = ", ".join(entry.presets)
        raise ConfigError(f"unknown preset {preset!r} for controller {name!r}; known: {known}")
    return entry.build(preset, model, overrides or {})


def describe() -> str:
    """Human-readable list of controllers and their presets (for the CLI)."""
    lines = ["Controllers (presets, default first):"]
    width = max(len(n) for n in _REGISTRY)
    for entry in _REGISTRY.values():
        lines.append(f"  {entry.name:<{width}}  {entry.description}")
        lines.append(f"  {'':<{width}}  presets: {', '.join(entry.presets)}")
    return "\n".join(lines)


register(
    "at2fsmc",
    "adaptive interval type-2 fuzzy sliding mode control, the paper's method (spec 4-8)",
    at2fsmc.PRESETS,
    at2fsmc.AT2FSMC,
)
register(
    "ctpd",
    "computed-torque PD with optional clamped integral (needs a model)",
    computed_torque.PRESETS,
    computed_torque.ComputedTorque,
)
register(
    "smc",
    "conventional sliding mode, u_r = k_mu*sgn(s), no filter (spec 9.1; needs a model)",
    smc.PRESETS,
    smc.ConventionalSmc,
)
register(
    "smc-sat",
    "sliding mode with a fixed boundary layer, u_r = k_mu*sat(s/psi) (spec 9.1; needs a model)",
    smc.SAT_PRESETS,
    smc.SaturatedSmc,
)
register(
    "nns-smc",
    "norm-normalised sign sliding mode of ref. [51], u_r = k_mu*s/|s| (spec 9.3; needs a model)",
    nns_smc.PRESETS,
    nns_smc.NormNormalisedSmc,
)
register(
    "fpid",
    "fractional-order PI^lambda D^mu of ref. [49], model-free (spec 9.2)",
    fpid.PRESETS,
    fpid.FractionalPid,
)
