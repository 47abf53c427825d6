"""A run's start-up: what the host loads before its emulator is started, and what it does
while the emulator starts (``run_session``'s ``meanwhile``)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from bench_helpers import wait_for_truth

from host.arm.trajectories import load_trajectory
from host.config import HostConfig
from host.controllers import make_controller
from host.run.loop import RunSettings
from host.run.session import BusChoice, run_session

ROOT = Path(__file__).resolve().parents[1]


def test_the_cli_starts_without_scipy_or_matplotlib() -> None:
    # ~1 s of imports that only the results need: loaded while the emulator starts.
    code = (
        "import json, sys; import host.cli.main; "
        "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules} & "
        "{'scipy', 'matplotlib', 'dask', 'drive_emulator'})))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert json.loads(out.stdout) == []


@pytest.mark.crossprocess
def test_meanwhile_runs_once_after_the_emulator_started_and_before_the_run(
    tmp_path: Path,
) -> None:
    cfg = HostConfig()
    settings = RunSettings(duration_s=0.1)
    ref = load_trajectory("circle", cfg.arm).sample(np.arange(settings.cycles) / 1000.0)
    ctrl = make_controller("ctpd", "default", cfg.arm)
    seen: list[tuple[bool, int]] = []
    ticks: list[int] = []

    def meanwhile() -> None:
        # The emulator's log is opened when its process is started; no cycle has run yet.
        seen.append(((tmp_path / "emulator.log").exists(), len(ticks)))

    result = run_session(
        ctrl,
        ref,
        settings,
        cfg,
        BusChoice(),
        tmp_path,
        log_bus=False,
        meanwhile=meanwhile,
        progress=ticks.append,
    )
    assert seen == [(True, 0)] and len(ticks) == settings.cycles
    assert not result.record.partial, result.record.stop_reason
    assert result.record.cycles == settings.cycles


ENTRY = [sys.executable, "-c", "from host.program import entry; entry()"]


def _program(*args: str, timeout: float) -> subprocess.CompletedProcess[str]:
    """The ``canarm`` program (host.program:entry) run to its end."""
    return subprocess.run(
        [*ENTRY, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.crossprocess
def test_the_program_leaves_at_once_with_every_result_whole(tmp_path: Path) -> None:
    # ``canarm`` (host.program:entry, then host.cli.main:entry) skips the interpreter's teardown
    # after play: everything must already be on disk, complete, and the exit code kept.
    (tmp_path / "bus.asc").write_text("an older run's log, of another format\n")
    res = _program("play", "--duration", "0.3", "--out", str(tmp_path), timeout=120)
    assert res.returncode == 0, res.stderr
    # the summary table went through a pipe's buffer: flushed before leaving
    listed = " ".join(res.stdout.split())
    assert f"results in {tmp_path}: metrics.json, trace.csv, bus.log, tracking.png" in listed
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["cycles"] == 300 and m["partial"] is False
    log_lines = (tmp_path / "bus.log").read_text().splitlines()
    assert len(log_lines) == m["frames_sent"] + m["frames_received"]
    trace_rows = (tmp_path / "trace.csv").read_text().splitlines()
    assert len(trace_rows) == 1 + 300
    assert (tmp_path / "tracking.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.crossprocess
def test_the_program_stopped_part_way_keeps_its_partial_results_and_exit_1(
    tmp_path: Path,
) -> None:
    proc = subprocess.Popen(
        [*ENTRY, "play", "--duration", "30", "--out", str(tmp_path), "--quiet"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_for_truth(proc, tmp_path, 20_000, 60.0)  # a few hundred steps in
        proc.send_signal(signal.SIGTERM)  # stopped from outside: ends like Ctrl-C
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["partial"] is True and 0 < m["cycles"] < 30000
    lines = (tmp_path / "bus.log").read_text().splitlines()
    assert len(lines) == m["frames_sent"] + m["frames_received"]
    assert len((tmp_path / "trace.csv").read_text().splitlines()) == 1 + m["cycles"]


def test_the_program_keeps_bad_input_to_one_line_and_exit_2(tmp_path: Path) -> None:
    res = _program("play", "--controller", "nope", "--out", str(tmp_path), timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [res.stderr.strip()]
    assert "unknown controller 'nope'" in res.stderr


# A Ctrl-C delivered exactly while the program imports its CLI: an import hook sends it.
_INTERRUPTED_IMPORT = """
import os, signal, sys
class _Hook:
    def find_spec(self, name, path, target=None):
        if name == "host.cli.main":
            os.kill(os.getpid(), signal.SIGINT)
        return None
sys.meta_path.insert(0, _Hook())
from host.program import entry
entry()
"""


def test_an_interrupt_while_the_program_loads_ends_it_without_a_traceback() -> None:
    """Nothing has started while the CLI is imported: the program ends (killed by SIGINT),
    with no KeyboardInterrupt traceback from inside an import."""
    res = subprocess.run(
        [sys.executable, "-c", _INTERRUPTED_IMPORT, "play", "--duration", "5"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert "Traceback" not in res.stderr and "KeyboardInterrupt" not in res.stderr, res.stderr
    assert res.returncode == -signal.SIGINT, (res.returncode, res.stderr)


_IGNORED = """
import signal
signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a non-interactive shell starts a job with &
import host.cli.main
host.cli.main.entry = lambda: print(signal.getsignal(signal.SIGINT) is signal.SIG_IGN)
from host.program import entry
entry()
"""


def test_a_program_started_with_sigint_ignored_keeps_ignoring_it() -> None:
    res = subprocess.run(
        [sys.executable, "-c", _IGNORED], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0 and res.stdout.strip() == "True", res.stdout + res.stderr
