"""The gain spaces ``canarm tune`` searches: per controller its base preset and dimensions
(a preset field set on both joints, or a derived value such as ctpd's ω_n that sets several
fields), with the built-in defaults; the tune spec file (host.studies.tune_spec) overrides them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from host.controllers import resolve_controller
from host.errors import CanarmError

__all__ = [
    "DEFAULT_SPACES",
    "DERIVED",
    "ControllerSpace",
    "Dimension",
    "TuneSpecError",
    "check_name",
    "is_number",
]


class TuneSpecError(CanarmError):
    """A tune spec is malformed, or names a gain or controller that has no search space."""


@dataclass(frozen=True, slots=True)
class Dimension:
    """One searched value: a preset field (both joints alike) or a derived one (ctpd's
    ``omega_n_rad_s``, fpid's ``kp_factor``), in [low, high], log-scale or linear."""

    name: str
    low: float
    high: float
    log: bool = False


@dataclass(frozen=True, slots=True)
class ControllerSpace:
    """A controller's search: its base preset (every field not searched), the dimensions and
    the values held fixed (not searched)."""

    controller: str
    preset: str
    dims: tuple[Dimension, ...]
    fixed: Mapping[str, float] = dataclasses.field(default_factory=dict)

    def gains(self, values: Mapping[str, float]) -> dict[str, Any]:
        """The ``gain.<field>`` parameters of a trial's runs for its sampled ``values``."""
        values = {**self.fixed, **values}
        config = resolve_controller(self.controller).presets[self.preset]
        derived = DERIVED.get(self.controller, {})
        out: dict[str, Any] = {}
        for name, v in values.items():
            if name in derived:
                continue
            current = _field(config, name)
            if isinstance(current, tuple):
                out[f"gain.{name}"] = [float(v)] * len(current)
            elif isinstance(current, int) and not isinstance(current, bool):
                out[f"gain.{name}"] = round(v)  # an integer field (fpid's memory_samples)
            else:
                out[f"gain.{name}"] = v
        if derived:
            out.update(_derived_gains(self.controller, values, config))
        return out

    def as_record(self) -> dict[str, Any]:
        return {
            "controller": self.controller,
            "preset": self.preset,
            "dims": [dataclasses.asdict(d) for d in self.dims],
            "fixed": dict(self.fixed),
        }


LOG_RATE = (2.0, 80.0)
"""Sliding-surface slope Λ and linear gain k_v, s⁻¹ (log-scale): scripts/tune.py's grid
{5..40} widened by 2.5x each way."""

DEFAULT_SPACES: Mapping[str, tuple[str, tuple[Dimension, ...]]] = {
    "at2fsmc": (
        "tuned",
        (
            Dimension("lambda_per_s", *LOG_RATE, log=True),
            Dimension("kv_per_s", *LOG_RATE, log=True),
            Dimension("b_psi_per_s", 5.0, 100.0, log=True),  # ψ0 = A_ψ k_μ / B_ψ
        ),
    ),
    "smc": (
        "tuned",
        (
            Dimension("lambda_per_s", *LOG_RATE, log=True),
            Dimension("kv_per_s", *LOG_RATE, log=True),
            Dimension("k_mu_rad_s2", 0.5, 20.0, log=True),
        ),
    ),
    "smc-sat": (
        "tuned",
        (
            Dimension("lambda_per_s", *LOG_RATE, log=True),
            Dimension("kv_per_s", *LOG_RATE, log=True),
            Dimension("psi_rad_s", 0.005, 0.5, log=True),
        ),
    ),
    "nns-smc": (
        "tuned",
        (
            Dimension("lambda_per_s", *LOG_RATE, log=True),
            Dimension("kv_per_s", *LOG_RATE, log=True),
            Dimension("k_mu_rad_s2", 0.5, 20.0, log=True),
        ),
    ),
    "ctpd": (
        "tuned",
        (
            Dimension("omega_n_rad_s", 5.0, 120.0, log=True),
            Dimension("integral_factor", 0.0, 2.0),
        ),
    ),
    "fpid": (
        "paper",
        (
            Dimension("kp_factor", 0.25, 8.0, log=True),
            Dimension("kd_factor", 0.25, 8.0, log=True),
        ),
    ),
}
"""Per controller: the base preset and the searched dimensions."""

DERIVED: Mapping[str, Mapping[str, str]] = {
    "ctpd": {
        "omega_n_rad_s": "kp = ω², kd = 2ω (ζ = 1)",
        "integral_factor": "ki = factor·ω³/8 (below kp·kd = 2ω³ for factor < 16)",
    },
    "fpid": {
        "kp_factor": "kp = factor x the base preset's (per joint)",
        "ki_factor": "ki = factor x the base preset's",
        "kd_factor": "kd = factor x the base preset's",
    },
}
"""Dimensions that are no preset field but set several (scripts/tune.py's mappings)."""


def _field(config: object, name: str) -> Any:
    if isinstance(config, Mapping):
        return config[name]
    return getattr(config, name)


def _fields(config: object) -> dict[str, Any]:
    if isinstance(config, Mapping):
        return dict(config)
    if dataclasses.is_dataclass(config):
        return {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
    return {}


def _derived_gains(controller: str, v: Mapping[str, float], config: object) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if controller == "ctpd":
        w = float(v.get("omega_n_rad_s", math.sqrt(float(_field(config, "kp_per_s2")))))
        if "omega_n_rad_s" in v:
            out["gain.kp_per_s2"] = w * w
            out["gain.kd_per_s"] = 2.0 * w
        if "integral_factor" in v:
            out["gain.ki_per_s3"] = float(v["integral_factor"]) * w**3 / 8.0
    elif controller == "fpid":
        for dim, name in (
            ("kp_factor", "kp_nm_per_rad"),
            ("ki_factor", "ki_nm_per_rad_s"),
            ("kd_factor", "kd_nm_s_per_rad"),
        ):
            if dim in v:
                out[f"gain.{name}"] = [float(g) * float(v[dim]) for g in _field(config, name)]
    return out


def is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def check_name(controller: str, preset: str, name: str, where: str) -> None:
    """That ``name`` is a derived dimension of the controller or a numeric field of its preset."""
    if name in DERIVED.get(controller, {}):
        return
    fields = _fields(resolve_controller(controller).presets[preset])
    current = fields.get(name)
    numeric = is_number(current) or (
        isinstance(current, tuple) and bool(current) and all(map(is_number, current))
    )
    if not numeric:
        known = [k for k, f in fields.items() if is_number(f) or isinstance(f, tuple)]
        known += list(DERIVED.get(controller, {}))
        raise TuneSpecError(
            f"{where}: {controller} has no numeric gain {name!r} (known: {', '.join(known)})"
        )
