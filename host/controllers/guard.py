"""How a controller that misbehaves during a run is reported: one line naming the controller,
what it did, the cycle (counted from 1) and the simulated time. The control loop
(host/run/loop.py) stops the run on these, safely, and keeps what it recorded.
A position or velocity controller's :class:`~host.controllers.base.DriveSetpoint` is checked
here too (:func:`setpoint_problem`), as is its ``command`` (:func:`unknown_interface`).
"""

from __future__ import annotations

import sysconfig
import traceback
from pathlib import Path

import numpy as np

from host.controllers.base import COMMAND_INTERFACES, DriveSetpoint

__all__ = [
    "controller_name",
    "location",
    "not_finite",
    "overran",
    "raised",
    "setpoint_problem",
    "unknown_interface",
    "wrong_output",
    "wrong_setpoint",
]


def controller_name(controller: object) -> str:
    """The name a controller is reported by: its ``name``, else its class's."""
    name = getattr(controller, "name", None)
    return name if isinstance(name, str) and name else type(controller).__name__


def _at(cycle: int, t_s: float) -> str:
    return f"at cycle {cycle}, t = {t_s:.3f} s"


def _library_dirs() -> tuple[Path, ...]:
    paths = sysconfig.get_paths()
    found = {Path(paths[k]).resolve() for k in ("stdlib", "platstdlib", "purelib", "platlib")}
    return (Path(__file__).resolve().parents[1], *found)  # canarm's host/ package too


def location(exc: BaseException) -> str:
    """`` (file.py line N)``: the innermost frame of the traceback in the user's own code
    (not canarm's, the standard library's or an installed package's)."""
    libraries = _library_dirs()
    for frame in reversed(traceback.extract_tb(exc.__traceback__)):
        if frame.filename.startswith("<"):  # <frozen ...>, <string>: no file of the user's
            continue
        path = Path(frame.filename).resolve()
        if not any(lib in path.parents for lib in libraries):
            return f" ({path.name} line {frame.lineno})"
    return ""


def raised(name: str, exc: BaseException, cycle: int, t_s: float, what: str = "") -> str:
    """``controller 'pd.py:PD' raised ValueError: ... at cycle 123, t = 0.122 s``."""
    text = " ".join(str(exc).split())
    call = f" {what}" if what else ""
    return (
        f"controller {name!r}{call} raised {type(exc).__name__}"
        + (f": {text}" if text else "")
        + f"{location(exc)} {_at(cycle, t_s)}"
    )


def wrong_output(name: str, out: object, cycle: int, t_s: float) -> str:
    """What is wrong with a step's result that is not a (2,) array of real numbers."""
    if isinstance(out, np.ndarray):
        got = f"an array of shape {out.shape} and dtype {out.dtype}"
    else:
        got = f"a {type(out).__name__}"
    return (
        f"controller {name!r} returned {got}, not a (2,) numpy array of joint torques in N·m, "
        + _at(cycle, t_s)
    )


def not_finite(name: str, tau: np.ndarray, cycle: int, t_s: float) -> str:
    values = ", ".join(f"{float(v):g}" for v in tau)
    return f"controller {name!r} returned non-finite torques [{values}] N·m {_at(cycle, t_s)}"


def overran(name: str, cycles: int, period_s: float, last_us: float, cycle: int, t_s: float) -> str:
    return (
        f"controller {name!r} overran the {period_s * 1e3:g} ms control period on {cycles} "
        f"consecutive cycles (the last step took {last_us / 1e3:.3g} ms) {_at(cycle, t_s)}: "
        "the run cannot keep its period"
    )


def unknown_interface(name: str, interface: str) -> str:
    known = ", ".join(COMMAND_INTERFACES)
    return f"controller {name!r} declares command = {interface!r}; known: {known}"


def _vector(value: object) -> str | None:
    """What is wrong with ``value`` as a (2,) array of finite real numbers (None: nothing)."""
    if not isinstance(value, np.ndarray):
        return f"a {type(value).__name__}"
    if value.shape != (2,) or value.dtype.kind not in "fiu":
        return f"an array of shape {value.shape} and dtype {value.dtype}"
    if not np.isfinite(value).all():
        return "[" + ", ".join(f"{float(v):g}" for v in value) + "]"
    return None


def setpoint_problem(out: object, interface: str) -> str | None:
    """What is wrong with a step's result for a ``"position"`` or ``"velocity"`` controller
    (None: a DriveSetpoint of finite (2,) arrays, with a position exactly in position
    control)."""
    if not isinstance(out, DriveSetpoint):
        return f"returned a {type(out).__name__}, not a DriveSetpoint"
    fields = {"dq_rad_s": out.dq_rad_s, "tau_ff_nm": out.tau_ff_nm}
    if interface == "position":
        if out.q_rad is None:
            return "returned a DriveSetpoint without q_rad (position control needs one)"
        fields = {"q_rad": out.q_rad, **fields}
    elif out.q_rad is not None:
        return "returned a DriveSetpoint with q_rad (velocity control takes none: None)"
    for key, value in fields.items():
        wrong = _vector(value)
        if wrong is not None:
            return f"returned {key} = {wrong}, not a (2,) numpy array of finite numbers"
    return None


def wrong_setpoint(name: str, problem: str, cycle: int, t_s: float) -> str:
    """``controller 'drive-pos' returned ..., at cycle N, t = ...``."""
    return f"controller {name!r} {problem}, {_at(cycle, t_s)}"
