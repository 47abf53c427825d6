"""Controller registry: every controller by name, each with its named gain presets.

>>> from host.arm.model import ROD
>>> ctl = make_controller("ctpd", "default", ROD.scaled(0.9))

A controller of your own needs no edit here: name it ``PATH.py:NAME`` or ``MODULE:NAME``,
or install it under the ``canarm.controllers`` entry-point group (host/controllers/plugins.py,
docs/controllers.md). A built-in is a module (a frozen config dataclass, a ``PRESETS`` dict
of configs, and a class built as ``Cls(config, model)`` that satisfies
:class:`~host.controllers.base.Controller`) and one :func:`register` line below.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from host.arm.model import ArmParams
from host.controllers import at2fsmc, computed_torque, drive_setpoints, fpid, nns_smc, smc
from host.controllers.base import Controller, JointState, Reference
from host.controllers.plugins import (
    ENTRY_POINT_GROUP,
    available,
    entry_point_controllers,
    resolve_controller,
)
from host.controllers.registry import (
    _REGISTRY,
    CONTROLLERS,
    ControllerEntry,
    ControllerSpec,
    register,
)
from host.errors import ConfigError

__all__ = [
    "Controller",
    "JointState",
    "Reference",
    "ControllerEntry",
    "ControllerSpec",
    "CONTROLLERS",
    "ENTRY_POINT_GROUP",
    "available",
    "register",
    "make_controller",
    "resolve_controller",
    "describe",
    "SETPOINT_BUILTINS",
]

SETPOINT_BUILTINS = ("drive-pos",)
"""The built-ins that command the drives' own loops rather than torque: not in the paper's
comparison (``canarm compare`` runs them when named)."""


def make_controller(
    name: str, preset: str, model: ArmParams, overrides: Mapping[str, Any] | None = None
) -> Controller:
    """A fresh controller ``name`` with gains ``preset``, using ``model`` for its model terms.

    ``name`` is anything :func:`resolve_controller` takes: a built-in's or an installed
    plugin's name, ``PATH.py:NAME`` or ``MODULE:NAME``. ``overrides`` replaces config fields
    by name (see :mod:`host.controllers.overrides`). Raises ConfigError listing the valid
    names (or that controller's presets).
    """
    entry = resolve_controller(name)
    if preset not in entry.presets:
        known = ", ".join(entry.presets)
        raise ConfigError(f"unknown preset {preset!r} for controller {name!r}; known: {known}")
    return entry.build(preset, model, overrides or {})


def describe() -> str:
    """Human-readable list of controllers and their presets (for the CLI): the built-ins,
    the installed plugins (their entry points), and how to name your own."""
    installed = entry_point_controllers()
    width = max(len(n) for n in (*_REGISTRY, *installed))

    def lines_of(entries: Mapping[str, ControllerEntry]) -> list[str]:
        out = []
        for entry in entries.values():
            out.append(f"  {entry.name:<{width}}  {entry.description}")
            out.append(f"  {'':<{width}}  presets: {', '.join(entry.presets)}")
            if entry.origin is not None:
                where = entry.origin.get("distribution") or entry.origin.get("entry_point")
                out.append(f"  {'':<{width}}  from: {where}")
        return out

    lines = ["Controllers (presets, default first):", *lines_of(_REGISTRY)]
    if installed:
        lines += [f"Installed ({ENTRY_POINT_GROUP} entry points):", *lines_of(installed)]
    lines.append(
        "Your own: --controller PATH.py:NAME or MODULE:NAME, NAME a class or function called "
        "as NAME(model, **gains) or a ControllerSpec (docs/controllers.md)."
    )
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
register(
    "drive-pos",
    "reference position and velocity to the drives' own position loops, inverse dynamics "
    "as torque feed-forward (the drives' gains; needs a model)",
    drive_setpoints.PRESETS,
    drive_setpoints.DrivePosition,
)
