"""What a study's run resolves to, recorded with its row so a resumed batch reuses a row only
for the very same run: the code (canarm's version, a digest of the source, the libraries),
the world (a scenario and the text of every base it starts from), the controller's gains and
the user's own files (a host config, a CSV trajectory) by their contents.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import importlib.util
import platform
import subprocess
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

from host.controllers import resolve_controller
from host.errors import CanarmError

__all__ = [
    "RUN_LIBRARIES",
    "SOURCE_PACKAGES",
    "builtin_scenarios_dir",
    "code_identity",
    "controller_config",
    "file_identity",
    "resolved_scenario",
    "source_commit",
]

SOURCE_PACKAGES = ("host", "drive_emulator", "firmware_model", "dbc")
"""The packages a bench run executes: the host's and the emulator's (a child process)."""
SOURCE_SUFFIXES = (".py", ".toml", ".dbc", ".csv")
RUN_LIBRARIES = ("numpy", "scipy", "pymunk", "numba", "python-can", "cantools", "msgpack")
"""The libraries whose versions can change a run's numbers."""


def _package_dir(name: str) -> Path | None:
    # find_spec of a top-level package locates it without importing it: the host still
    # never imports the emulator. It is the package ``python -m drive_emulator`` runs (the
    # same interpreter and environment: host/drives/spawn.py).
    try:
        found = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    if found is None or not found.submodule_search_locations:
        return None
    return Path(next(iter(found.submodule_search_locations)))


def _version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


@functools.cache
def code_identity() -> dict[str, Any]:
    """The code a run executes: canarm's version, a SHA-256 over the source files of
    :data:`SOURCE_PACKAGES` (committed or not), the versions of :data:`RUN_LIBRARIES` and
    Python's. Computed once per process (~10 ms)."""
    digest = hashlib.sha256()
    for name in SOURCE_PACKAGES:
        folder = _package_dir(name)
        digest.update(f"{name}:{folder is not None}\0".encode())
        if folder is None:
            continue
        files = sorted(
            p
            for p in folder.rglob("*")
            if p.suffix in SOURCE_SUFFIXES and "__pycache__" not in p.parts and p.is_file()
        )
        for path in files:
            digest.update(f"{path.relative_to(folder).as_posix()}\0".encode())
            digest.update(hashlib.sha256(path.read_bytes()).digest())
    return {
        "canarm": _version("canarm"),
        "source_sha256": digest.hexdigest(),
        "libraries": {name: _version(name) for name in RUN_LIBRARIES},
        "python": platform.python_version(),
    }


@functools.cache
def source_commit() -> str | None:
    """The git commit of the source tree, if it is a git checkout (for the record only:
    :func:`code_identity` is what decides, and sees uncommitted changes too)."""
    folder = _package_dir("host")
    if folder is None or not (folder.parent / ".git").exists():
        return None
    try:
        done = subprocess.run(
            ["git", "-C", str(folder.parent), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    commit = done.stdout.strip()
    return commit if done.returncode == 0 and commit else None


def builtin_scenarios_dir() -> Path | None:
    """drive_emulator's folder of built-in scenarios (found, not imported)."""
    folder = _package_dir("drive_emulator")
    return folder / "scenarios" if folder is not None else None


def resolved_scenario(text: str, folder: Path | None) -> dict[str, Any]:
    """A scenario file's world as the emulator resolves it: its text, and the text of each
    base it starts from (``base = "default"``: a built-in name, else a path relative to the
    file's ``folder``), in order. A base that cannot be read is recorded as such (the run
    itself then says why it cannot start)."""
    bases: list[dict[str, Any]] = []
    current = text
    for _ in range(16):  # a longer chain loops (the emulator refuses it)
        try:
            base = tomllib.loads(current).get("base")
        except tomllib.TOMLDecodeError as exc:
            bases.append({"error": f"not valid TOML: {exc}"})
            break
        if not isinstance(base, str):
            break
        builtin = builtin_scenarios_dir()
        path: Path | None = None
        if builtin is not None and "/" not in base and (builtin / f"{base}.toml").is_file():
            path = builtin / f"{base}.toml"
        elif folder is not None:
            path = folder / base
        try:
            if path is None:
                raise OSError("no folder to find it in")
            current = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            bases.append({"base": base, "error": str(exc)})
            break
        bases.append({"base": base, "text": current})
        folder = None if path.parent == builtin else path.parent  # as the emulator's _read
    return {"text": text, "bases": bases}


def controller_config(
    controller: str, preset: str, overrides: Mapping[str, str] | Iterable[tuple[str, str]]
) -> dict[str, Any]:
    """The controller's gains as a run resolves them: its preset's config with the overrides
    applied, every field (a controller or preset that does not exist: the error, which the
    run itself reports). A controller not built in adds its ``origin``: its file's SHA-256
    among it, so an edited controller file is a different run."""
    try:
        entry = resolve_controller(controller)
        if preset not in entry.presets:
            raise CanarmError(f"no preset {preset!r} of controller {controller!r}")
        config = entry.config(preset, dict(overrides))
    except CanarmError as exc:
        return {"error": str(exc)}
    origin = {} if entry.origin is None else {"origin": dict(entry.origin)}
    if is_dataclass(config) and not isinstance(config, type):
        return {"type": type(config).__qualname__, **asdict(config), **origin}
    if isinstance(config, Mapping):
        return {"type": "gains", **dict(config), **origin}
    return {"type": type(config).__qualname__, "repr": repr(config), **origin}


def file_identity(path: str | Path | None) -> dict[str, Any] | None:
    """A user's file by its contents: size and SHA-256 (None: no file; one that cannot be
    read: the error, which the run itself then reports), so an edited file is another run."""
    if path is None:
        return None
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        return {"error": str(exc)}
    return {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}
