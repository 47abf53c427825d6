"""canarm's pytest plugin (entry point ``pytest11`` ``canarm``; docs/testing.md).

Fixtures ``canarm_bench`` (trajectories played through the bench, results in the test's
``tmp_path``) and ``canarm_drives`` (emulated drives for a host of the user's own), the
options ``--canarm-target`` and ``--canarm-real-drives``, the ``canarm_drives`` marker, and
a report section naming the run directories of a failed test's plays. It loads in every
pytest session of an environment where canarm is installed, so canarm itself (numpy, the
bench) is imported only when a test asks for a fixture.
"""

from __future__ import annotations

import itertools
from collections.abc import Generator, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

from host.testing.target import TARGET_FORMS, Target, parse_target

if TYPE_CHECKING:
    from host.testing.bench import Bench
    from host.testing.drives import DrivesFactory

__all__ = [
    "canarm_bench",
    "canarm_drives",
    "pytest_addoption",
    "pytest_configure",
    "pytest_report_header",
    "pytest_runtest_makereport",
]

_TARGET = pytest.StashKey[Target]()
_BENCH = pytest.StashKey["Bench"]()
_MARKER_KEYS = ("mode", "scenario", "faults", "seed", "node_ids", "host_timeout_s")


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("canarm", "canarm: controllers and hosts against emulated drives")
    group.addoption(
        "--canarm-target",
        default="emulator",
        metavar="TARGET",
        help=f"Where canarm_bench and canarm_drives find drives: {TARGET_FORMS} (default: "
        "emulator, one of its own per play on a private udp bus).",
    )
    group.addoption(
        "--canarm-real-drives",
        action="store_true",
        default=False,
        help="Allow --canarm-target attach:...: drives canarm does not start, real ones perhaps.",
    )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "canarm_drives(mode=, scenario=, faults=, seed=, node_ids=, host_timeout_s=): "
        "defaults for the canarm_drives fixture's calls in this test",
    )
    try:
        target = parse_target(config.getoption("canarm_target"))
    except ValueError as exc:
        raise pytest.UsageError(str(exc)) from None
    if target.real_drives and not config.getoption("canarm_real_drives"):
        raise pytest.UsageError(
            f"--canarm-target {target.text} uses drives canarm does not start, real ones "
            "perhaps: add --canarm-real-drives to allow it"
        )
    config.stash[_TARGET] = target


def pytest_report_header(config: pytest.Config) -> str:
    return f"canarm: --canarm-target {config.stash[_TARGET].text}"


def _usable_target(config: pytest.Config) -> Target:
    target = config.stash[_TARGET]
    reason = target.unavailable()
    if reason is not None:
        pytest.skip(reason)
    return target


@pytest.fixture
def canarm_bench(request: pytest.FixtureRequest, tmp_path: Path) -> Bench:
    """``canarm_bench.play(controller, trajectory="circle", duration_s=2.0,
    scenario="ideal", **options)``: one lockstep run through the bench, its result files in
    ``tmp_path/canarm-N``; returns ``.metrics``, ``.trace`` and ``.out_dir``."""
    target = _usable_target(request.config)
    from host.testing.bench import Bench

    count = itertools.count(1)
    node = request.node

    def new_dir() -> Path:
        path = tmp_path / f"canarm-{next(count)}"
        path.mkdir()
        return path

    bench = Bench(target, new_dir, lambda name, value: node.user_properties.append((name, value)))
    node.stash[_BENCH] = bench
    return bench


@pytest.fixture
def canarm_drives(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[DrivesFactory]:
    """``canarm_drives(mode="lockstep", scenario="ideal", faults=None, seed=0)``: emulated
    drives; ``can.Bus(**drives.bus_kwargs)`` opens their bus, ``drives.node_ids`` names the
    axes. Every emulator started is stopped, and checked gone, at teardown."""
    target = _usable_target(request.config)
    from host.testing.drives import DrivesFactory

    marker = request.node.get_closest_marker("canarm_drives")
    defaults: dict[str, Any] = {}
    if marker is not None:
        unknown = sorted(set(marker.kwargs) - set(_MARKER_KEYS))
        if marker.args or unknown:
            raise pytest.UsageError(
                f"@pytest.mark.canarm_drives takes keywords {', '.join(_MARKER_KEYS)}"
                + (f" (not {', '.join(unknown)})" if unknown else " only")
            )
        defaults = dict(marker.kwargs)
    factory = DrivesFactory(target, tmp_path, defaults)
    yield factory
    factory.close()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(
    item: pytest.Item, call: pytest.CallInfo[None]
) -> Generator[None, Any, None]:
    """A failed test that played through ``canarm_bench`` gets a ``canarm_bench`` section:
    each play's run directory and headline metrics."""
    outcome = yield
    report = outcome.get_result()
    bench = item.stash.get(_BENCH, None)
    if bench is not None and bench.plays and report.failed:
        from host.testing.bench import describe_plays

        report.sections.append(("canarm_bench", describe_plays(bench.plays)))
