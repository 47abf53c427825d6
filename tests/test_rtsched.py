"""--rt-priority: SCHED_FIFO for real-time runs, and clear errors where it cannot be had."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from host.errors import ConfigError
from host.run.rtsched import (
    CPU_LATENCY_DEVICE,
    CPU_LATENCY_ENV,
    CpuWakeupLatency,
    throughput_worker,
    use_fifo,
)

needs_sched = pytest.mark.skipif(
    not hasattr(os, "sched_setscheduler"), reason="no POSIX real-time scheduling here"
)


@needs_sched
def test_use_fifo_sets_the_policy_and_children_inherit_it() -> None:
    code = (
        "import os, subprocess, sys\n"
        "from host.run.rtsched import use_fifo\n"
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


# --- the CPU wake-up latency request (PM QoS) ------------------------------------------------


def test_the_request_is_written_as_the_kernel_reads_it_and_ends_with_the_context(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A plain file stands in for /dev/cpu_dma_latency: the kernel takes one native s32 (us).
    monkeypatch.delenv(CPU_LATENCY_ENV, raising=False)
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    with CpuWakeupLatency(device=str(device)) as req:
        assert req.held and req.target_us == 0
        assert req.status == f"0 us requested ({device})"
    assert not req.held
    assert device.read_bytes() == struct.pack("=i", 0)
    monkeypatch.setenv(CPU_LATENCY_ENV, "25")
    device.write_bytes(b"")
    with CpuWakeupLatency(device=str(device)) as req:
        assert req.target_us == 25
    assert device.read_bytes() == struct.pack("=i", 25)


def test_off_makes_no_request(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(CPU_LATENCY_ENV, "off")
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    with CpuWakeupLatency(device=str(device)) as req:
        assert not req.held
    assert req.status == f"not requested ({CPU_LATENCY_ENV}=off)"
    assert device.read_bytes() == b""


@pytest.mark.parametrize("value", ["-1", "fast", "1e3", str(2**31)])
def test_a_bad_setting_is_a_config_error(value: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(CPU_LATENCY_ENV, value)
    with pytest.raises(ConfigError, match=CPU_LATENCY_ENV):
        CpuWakeupLatency()


def test_a_machine_without_the_device_runs_on_and_says_so(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(CPU_LATENCY_ENV, raising=False)
    missing = tmp_path / "nothing-here"
    with CpuWakeupLatency(device=str(missing)) as req:
        assert not req.held
    assert req.status == f"not available (no {missing})"
    read_only = tmp_path / "read-only"
    read_only.write_bytes(b"")
    read_only.chmod(0o444)
    with CpuWakeupLatency(device=str(read_only)) as req:
        # root may write a read-only file; anyone else is refused, and says so
        assert req.held or req.status.startswith("not available")


@pytest.mark.skipif(
    not os.access(CPU_LATENCY_DEVICE, os.W_OK), reason=f"{CPU_LATENCY_DEVICE} not writable here"
)
def test_the_real_device_takes_the_request(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(CPU_LATENCY_ENV, raising=False)
    with CpuWakeupLatency() as req:
        assert req.held, req.status


def test_a_throughput_worker_drops_the_spin_and_the_request_unless_chosen(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from dbc.transport.udp import SPIN_ENV

    monkeypatch.delenv(CPU_LATENCY_ENV, raising=False)
    monkeypatch.delenv(SPIN_ENV, raising=False)
    throughput_worker()
    assert os.environ[CPU_LATENCY_ENV] == "off" and os.environ[SPIN_ENV] == "0"
    assert CpuWakeupLatency().status == f"not requested ({CPU_LATENCY_ENV}=off)"
    monkeypatch.setenv(CPU_LATENCY_ENV, "0")  # the user's choice stands
    monkeypatch.setenv(SPIN_ENV, "300")
    throughput_worker()
    assert os.environ[CPU_LATENCY_ENV] == "0" and os.environ[SPIN_ENV] == "300"
