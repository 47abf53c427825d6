"""--rt-priority: SCHED_FIFO for real-time runs, and clear errors where it cannot be had."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from host.errors import ConfigError
from host.rtsched import use_fifo

needs_sched = pytest.mark.skipif(
    not hasattr(os, "sched_setscheduler"), reason="no POSIX real-time scheduling here"
)


@needs_sched
def test_use_fifo_sets_the_policy_and_children_inherit_it() -> None:
    code = (
        "import os, subprocess, sys\n"
        "from host.rtsched import use_fifo\n"
        "try:\n"
        "    use_fifo(10)\n"
        "except Exception as exc:\n"
        "    print('denied', exc); sys.exit(0)\n"
        "child = subprocess.run([sys.executable, '-c', 'import os; print(os.sched_getscheduler(0),"
        " os.sched_getparam(0).sched_priority)'], capture_output=True, text=True)\n"
        "me = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority\n"
        "print(*me, child.stdout.strip())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    if out.stdout.startswith("denied"):
        pytest.skip(f"no real-time scheduling for this user: {out.stdout.strip()}")
    fifo = str(os.SCHED_FIFO)
    assert out.stdout.split() == [fifo, "10", fifo, "10"]


@needs_sched
@pytest.mark.parametrize("priority", [0, 100, -5])
def test_a_priority_outside_the_fifo_range_is_refused(priority: int) -> None:
    with pytest.raises(ConfigError, match=r"SCHED_FIFO priorities are 1\.\.99"):
        use_fifo(priority)


@needs_sched
def test_without_the_right_the_error_says_what_is_needed(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with pytest.raises(ConfigError, match="CAP_SYS_NICE"):
        use_fifo(20)
