"""canarm for a test suite: a pytest plugin (host/testing/plugin.py, docs/testing.md) whose
fixtures play controllers through the bench (``canarm_bench``) and give a host of the
user's own emulated drives to talk to (``canarm_drives``).

The names below are importable from here for type hints; they load the bench on first use,
so that pytest, which loads the plugin in every session, does not.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from host.testing.bench import Bench, PlayResult
    from host.testing.drives import Drives, DrivesFactory
    from host.testing.target import Target

__all__ = ["Bench", "Drives", "DrivesFactory", "PlayResult", "Target"]

_HOMES = {
    "Bench": "host.testing.bench",
    "PlayResult": "host.testing.bench",
    "Drives": "host.testing.drives",
    "DrivesFactory": "host.testing.drives",
    "Target": "host.testing.target",
}


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'host.testing' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(home), name)
