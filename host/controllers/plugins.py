"""Controllers from outside canarm, by the string that names them: ``PATH.py:NAME`` (a file),
``MODULE:NAME`` (an importable module) or the name of an installed package's entry point in
the group ``canarm.controllers``. :func:`resolve_controller` turns any such string (or a
built-in's name) into its :class:`~host.controllers.registry.ControllerEntry`; every command
resolves controllers through it.

NAME is a :class:`~host.controllers.registry.ControllerSpec` (presets, ``--preset`` and
``--set`` as a built-in's) or a class or function called as ``NAME(model, **gains)``. What it
builds must have ``reset()`` and ``step(ref, meas, dt)``; it is recorded and reported under
the string that selected it. Entry points are loaded one by one, on first need: a broken
one is skipped with one warning line on stderr and never hides the others or the built-ins.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import importlib.util
import re
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from types import ModuleType
from typing import Any

from host.controllers.base import Controller
from host.controllers.guard import location
from host.controllers.registry import (
    CONTROLLERS,
    ControllerEntry,
    ControllerSpec,
    entry_from_factory,
    entry_from_spec,
)
from host.errors import ConfigError

__all__ = [
    "ENTRY_POINT_GROUP",
    "UserController",
    "anchored",
    "available",
    "entry_point_controllers",
    "is_path_spec",
    "resolve_controller",
]

ENTRY_POINT_GROUP = "canarm.controllers"

_RESOLVED: dict[str, ControllerEntry] = {}
_ENTRY_POINTS: dict[str, ControllerEntry] | None = None


class UserController:
    """A controller from outside canarm under the name that selected it. ``step`` and
    ``reset`` are the wrapped object's own bound methods (no extra call per cycle); any
    other attribute (``diagnostics``, ...) is the wrapped object's."""

    __slots__ = ("name", "wrapped", "step", "reset")

    def __init__(self, name: str, wrapped: object) -> None:
        self.name = name
        self.wrapped = wrapped
        self.step = getattr(wrapped, "step")  # noqa: B009 (an object, to the type checker)
        self.reset = getattr(wrapped, "reset")  # noqa: B009

    def __getattr__(self, attr: str) -> Any:
        if attr in UserController.__slots__:  # not set yet (a copy being made)
            raise AttributeError(attr)
        return getattr(self.wrapped, attr)


def _adopter(name: str) -> Callable[[object], Controller]:
    def adopt(made: object) -> Controller:
        missing = [m for m in ("reset", "step") if not callable(getattr(made, m, None))]
        if missing:
            raise ConfigError(
                f"controller {name!r} built a {type(made).__name__}, which has no "
                f"{' or '.join(m + '()' for m in missing)}: a controller needs reset() and "
                "step(ref, meas, dt)"
            )
        return UserController(name, made)

    return adopt


def _digest(path: str | None) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest() if path else None
    except OSError:
        return None


def _entry(name: str, obj: object, origin: Mapping[str, Any]) -> ControllerEntry:
    """The entry of what NAME names: a ControllerSpec, or a class or factory."""
    adopt = _adopter(name)
    if isinstance(obj, ControllerSpec):
        return entry_from_spec(name, obj, origin, adopt)
    if callable(obj):
        doc = (getattr(obj, "__doc__", None) or "").strip().splitlines()
        description = doc[0] if doc else f"{getattr(obj, '__qualname__', name)}(model, **gains)"
        return entry_from_factory(name, obj, description, adopt, origin)
    raise ConfigError(
        f"controller {name!r} is a {type(obj).__name__}: it must be a ControllerSpec, or a "
        "class or function called as NAME(model, **gains)"
    )


def is_path_spec(spec: str) -> bool:
    """``PATH.py:NAME``: a controller in a file."""
    path, sep, _ = spec.rpartition(":")
    return bool(sep) and path.endswith(".py")


def anchored(spec: str, folder: Path) -> str:
    """``spec`` with a relative ``PATH.py`` read from ``folder`` (a sweep spec's folder)."""
    if not is_path_spec(spec):
        return spec
    path, _, attr = spec.rpartition(":")
    return f"{(folder / path).resolve()}:{attr}"


def _attribute(spec: str, module: ModuleType, attr: str) -> object:
    obj: object = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            names = ", ".join(n for n in dir(module) if not n.startswith("_"))
            raise ConfigError(f"controller {spec!r}: {module.__name__} has no {attr!r} ({names})")
        obj = getattr(obj, part)
    return obj


def _import_failed(spec: str, what: str, exc: BaseException) -> ConfigError:
    text = " ".join(str(exc).split())
    return ConfigError(
        f"controller {spec!r}: importing {what} raised {type(exc).__name__}: {text}{location(exc)}"
    )


def _from_file(spec: str) -> ControllerEntry:
    text, _, attr = spec.rpartition(":")
    path = Path(text).expanduser().resolve()
    if not path.is_file():
        raise ConfigError(f"controller {spec!r}: no such file {text}")
    stem = re.sub(r"\W", "_", path.stem)
    modname = f"canarm_user_{stem}_{hashlib.sha256(str(path).encode()).hexdigest()[:12]}"
    module = sys.modules.get(modname)
    if module is None:
        found = importlib.util.spec_from_file_location(modname, path)
        if found is None or found.loader is None:
            raise ConfigError(f"controller {spec!r}: {text} cannot be imported")
        module = importlib.util.module_from_spec(found)
        sys.modules[modname] = module  # dataclasses and pickle look a class's module up
        try:
            found.loader.exec_module(module)
        except (Exception, SystemExit) as exc:  # a file that exits on import: one line too
            del sys.modules[modname]
            raise _import_failed(spec, text, exc) from None
    obj = _attribute(spec, module, attr)
    return _entry(spec, obj, {"file": str(path), "sha256": _digest(str(path))})


def _from_module(spec: str) -> ControllerEntry:
    modname, _, attr = spec.rpartition(":")
    try:
        module = importlib.import_module(modname)
    except (Exception, SystemExit) as exc:
        raise _import_failed(spec, modname, exc) from None
    obj = _attribute(spec, module, attr)
    file = getattr(module, "__file__", None)
    return _entry(spec, obj, {"module": modname, "file": file, "sha256": _digest(file)})


def _warn(text: str) -> None:
    print(f"canarm: warning: {text}", file=sys.stderr, flush=True)


def entry_point_controllers(refresh: bool = False) -> Mapping[str, ControllerEntry]:
    """The controllers installed packages declare in the ``canarm.controllers`` entry-point
    group, loaded once per process (``refresh``: again). Each broken one (it does not import,
    is not a controller, or takes a name already used) is skipped with one warning line."""
    global _ENTRY_POINTS
    if _ENTRY_POINTS is not None and not refresh:
        return _ENTRY_POINTS
    found: dict[str, ControllerEntry] = {}
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        dist = getattr(ep, "dist", None)
        source = f"{ep.value}" + (f", from {dist.name} {dist.version}" if dist else "")
        label = f"controller plugin {ep.name!r} ({source})"
        clash = (
            "is a built-in's"
            if ep.name in CONTROLLERS
            else "is another plugin's"
            if ep.name in found
            else "has a ':' (a MODULE:NAME)"
            if ":" in ep.name
            else ""
        )
        if clash:
            _warn(f"{label} skipped: its name {clash}")
            continue
        try:
            obj = ep.load()
            module = sys.modules.get(ep.module)
            file = getattr(module, "__file__", None)
            origin = {"entry_point": f"{ep.name} = {ep.value}", "file": file}
            origin["distribution"] = f"{dist.name} {dist.version}" if dist else None
            origin["sha256"] = _digest(file)
            found[ep.name] = _entry(ep.name, obj, origin)
        except Exception as exc:  # a plugin's failure is its own: skip it, keep the rest
            text = " ".join(str(exc).split())
            _warn(f"{label} skipped: {type(exc).__name__}: {text}")
    _ENTRY_POINTS = found
    _RESOLVED.clear()
    return found


def available() -> dict[str, ControllerEntry]:
    """Every controller that can be named alone: the built-ins, then the installed ones."""
    return {**CONTROLLERS, **entry_point_controllers()}


def resolve_controller(spec: str) -> ControllerEntry:
    """The controller ``spec`` names: a built-in's or an installed plugin's name,
    ``PATH.py:NAME`` or ``MODULE:NAME``. ConfigError (one line) if it names none, does not
    import, or is not a controller."""
    entry = CONTROLLERS.get(spec) or _RESOLVED.get(spec)
    if entry is not None:
        return entry
    if is_path_spec(spec):
        entry = _from_file(spec)
    elif ":" in spec:
        entry = _from_module(spec)
    else:
        entry = entry_point_controllers().get(spec)
        if entry is None:
            known = ", ".join(available())
            raise ConfigError(
                f"unknown controller {spec!r}; known controllers: {known} (or your own: "
                "PATH.py:NAME or MODULE:NAME, docs/controllers.md)"
            )
    _RESOLVED[spec] = entry
    return entry
