"""``canarm play --live``: the observer never blocks the loop, both servers bind 127.0.0.1
only, a port in use is one line and no run, and (crossprocess) a lockstep run streams to
the page in a headless Chromium and to a Foxglove WebSocket client, exactly the values of
its trace.csv, while its trace.csv stays byte-identical to a run without the view."""

from __future__ import annotations

import json
import os
import re
import socket
import struct
import subprocess
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from host.arm.model import ArmParams
from host.live.mailbox import ViewObserver
from host.run.loop import RunRecord

ROOT = Path(__file__).resolve().parents[1]
ENTRY = "import sys; sys.argv[0] = 'canarm'; from host.program import entry; entry()"
CANARM = [sys.executable, "-c", ENTRY]
CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
LIVE_LINE = re.compile(
    r"^canarm: live view at (http://127\.0\.0\.1:\d+/) \(Foxglove: (ws://127\.0\.0\.1:\d+)\)$"
)
RUN_ARGS = ("--duration", "20", "--quiet")
MIN_RATE_PER_S = 20.0  # the bound; the view publishes at 30/s (VIEW_PERIOD_S)


class _States:
    def __init__(self) -> None:
        self.calls = 0

    def axis_states(self) -> dict[int, tuple[int, int] | None]:
        self.calls += 1
        return {0: (8, 0), 1: None}


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_the_observer_posts_once_per_view_period_and_drops_what_was_not_taken() -> None:
    clock = _Clock()
    obs = ViewObserver(period_s=0.02, clock=clock)
    client = _States()
    rec = RunRecord.empty(10)
    for k in range(10):  # cycles 1 ms apart: only k = 0 is a view frame within 10 ms
        clock.now = k * 0.001
        obs(rec, k, client)
    assert (obs.posted, obs.dropped, client.calls) == (1, 0, 1)
    # The publisher is stuck (takes nothing): every further frame replaces the last one.
    for i in range(1, 6):
        clock.now = i * 0.025
        obs(rec, i, client)
    assert (obs.posted, obs.dropped) == (6, 5)
    frame = obs.take(0.0)
    assert frame is not None and frame.k == 5 and frame.states == {0: (8, 0), 1: None}
    assert obs.take(0.0) is None and obs.taken == 1


def test_the_observer_returns_at_once_while_the_publisher_holds_the_mailbox() -> None:
    clock = _Clock()
    obs = ViewObserver(period_s=0.02, clock=clock)
    client = _States()
    rec = RunRecord.empty(4)
    obs._lock.acquire()  # the publisher stuck in the middle of a take
    try:
        done = threading.Event()

        def loop() -> None:
            for k in range(4):
                clock.now = k * 0.025
                obs(rec, k, client)
            done.set()

        threading.Thread(target=loop, daemon=True).start()
        assert done.wait(10.0), "the observer blocked on the publisher"
    finally:
        obs._lock.release()
    assert (obs.posted, obs.dropped, client.calls) == (0, 4, 0)


def test_the_observer_never_raises_into_the_loop() -> None:
    class Broken:
        def axis_states(self) -> dict[int, tuple[int, int] | None]:
            raise RuntimeError("a client bug")

    obs = ViewObserver(period_s=0.0)
    obs(RunRecord.empty(1), 0, Broken())
    assert (obs.posted, obs.dropped) == (0, 1)


def _listening_addresses(port: int) -> set[str]:
    """The local addresses of the TCP sockets listening on ``port`` (from /proc/net)."""
    found = set()
    for name in ("tcp", "tcp6"):
        path = Path("/proc/net") / name
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, hexport = local.split(":")
            if state == "0A" and int(hexport, 16) == port:  # 0A: LISTEN
                if len(addr) == 8:
                    found.add(socket.inet_ntop(socket.AF_INET, bytes.fromhex(addr)[::-1]))
                else:
                    raw = b"".join(bytes.fromhex(addr[i : i + 8])[::-1] for i in range(0, 32, 8))
                    found.add(socket.inet_ntop(socket.AF_INET6, raw))
    return found


@pytest.fixture
def view() -> Iterator[Any]:
    pytest.importorskip("foxglove")
    from host.live.view import LiveView

    v = LiveView(ArmParams.rod(), [0, 1], "ctpd", 0)
    yield v
    v.stop()


def test_both_servers_listen_on_127_0_0_1_only(view: Any) -> None:
    if not Path("/proc/net/tcp").exists():
        pytest.skip("no /proc/net/tcp to read the listening sockets from")
    ws_port = int(view.ws_url.rsplit(":", 1)[1])
    http_port = int(view.page_url.rstrip("/").rsplit(":", 1)[1])
    assert _listening_addresses(ws_port) == {"127.0.0.1"}
    assert _listening_addresses(http_port) == {"127.0.0.1"}
    info = json.loads(_http_get(view.page_url + "info.json"))
    assert info["ws_url"] == view.ws_url
    assert (info["l1_m"], info["l2_m"]) == (ArmParams.rod().l1_m, ArmParams.rod().l2_m)
    assert b"live.js" in _http_get(view.page_url)


def test_a_stuck_publisher_never_blocks_the_observer(view: Any) -> None:
    stuck, release = threading.Event(), threading.Event()

    def publish(frame: Any) -> None:
        stuck.set()
        release.wait(30.0)

    view._publish = publish
    obs = view.observer
    obs.period_s = 0.0  # every call is a view frame
    rec, client = RunRecord.empty(200), _States()
    try:
        obs(rec, 0, client)
        assert stuck.wait(10.0)
        for k in range(1, 200):
            obs(rec, k, client)  # returns although the publisher is stuck
    finally:
        release.set()
    stats = view.stop()
    assert obs.taken == 1 and obs.posted == 200
    assert stats.sent == 1 and stats.dropped == 199  # 198 replaced + the last never taken


def _http_get(url: str) -> bytes:
    import urllib.request

    with urllib.request.urlopen(url, timeout=10) as r:
        return bytes(r.read())


def test_a_live_port_in_use_is_one_line_and_no_run(tmp_path: Path) -> None:
    pytest.importorskip("foxglove")
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        out = subprocess.run(
            [*CANARM, "play", "--live", "--live-port", str(port), "--out", str(tmp_path / "r"),
             "--duration", "0.1", "--quiet"],
            capture_output=True, text=True, timeout=120, cwd=ROOT,
        )  # fmt: skip
    assert out.returncode != 0
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("canarm: error: --live: "), out.stderr
    assert f"127.0.0.1:{port}" in lines[0] and "Traceback" not in out.stderr
    assert not (tmp_path / "r" / "trace.csv").exists()


# ---- crossprocess: a real lockstep run with the page open in a headless Chromium ----


def _browser_missing() -> str | None:
    """Why the page cannot be driven here (None: it can)."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed"
    for path in (CHROMIUM, CHROMEDRIVER):
        if not os.access(path, os.X_OK):
            return (
                f"{path} is missing: scripts/setup-browser installs Debian's chromium and "
                "chromium-driver (needs root and apt-get)"
            )
    return None


@dataclass
class _LiveRun:
    out: Path
    returncode: int
    stderr: str
    ws_server_info: dict[str, Any]
    ws_topics: set[str]
    ws_state: dict[str, Any]
    ws_header: tuple[int, int, int]
    updates: list[dict[str, Any]] | None
    browser_skip: str | None


_Seen = tuple[dict[str, Any], set[str], dict[str, Any], tuple[int, int, int]]


def _foxglove_client(ws_url: str) -> _Seen:
    """A small client of the protocol: serverInfo, advertise, one /arm/state message."""
    import websocket  # websocket-client (selenium's own dependency)

    ws = websocket.create_connection(ws_url, subprotocols=["foxglove.sdk.v1"], timeout=30)
    try:
        info: dict[str, Any] = {}
        channels: dict[str, int] = {}
        while not info or "/arm/state" not in channels:
            m = json.loads(ws.recv())
            if m["op"] == "serverInfo":
                info = m
            elif m["op"] == "advertise":
                channels.update({c["topic"]: c["id"] for c in m["channels"]})
        subscription = {"id": 7, "channelId": channels["/arm/state"]}
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [subscription]}))
        while True:
            frame = ws.recv()
            if isinstance(frame, bytes):
                break
        op, sub, log_ns = struct.unpack_from("<BIQ", frame)
        return info, set(channels), json.loads(frame[13:]), (op, sub, log_ns)
    finally:
        ws.close()


@pytest.fixture(scope="module")
def live_run(tmp_path_factory: pytest.TempPathFactory) -> _LiveRun:
    pytest.importorskip("websocket")
    out = tmp_path_factory.mktemp("live") / "run"
    proc = subprocess.Popen(
        [*CANARM, "play", "--live", "--live-port", "0", "--out", str(out), *RUN_ARGS],
        stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, cwd=ROOT,
    )  # fmt: skip
    assert proc.stderr is not None
    try:
        first = proc.stderr.readline().rstrip("\n")
        m = LIVE_LINE.match(first)
        assert m, first + proc.stderr.read()
        page_url, ws_url = m.group(1), m.group(2)
        info, topics, state, header = _foxglove_client(ws_url)
        skip = _browser_missing()
        if skip is not None and os.environ.get("CANARM_REQUIRE_BROWSER"):
            pytest.fail(f"CANARM_REQUIRE_BROWSER is set but {skip}")
        updates = None
        if skip is None:
            updates = _watch_page(page_url, proc)
        rest = proc.stderr.read()
        proc.wait(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return _LiveRun(out, proc.returncode, first + "\n" + rest, info, topics, state, header,
                    updates, skip)  # fmt: skip


def _watch_page(page_url: str, proc: subprocess.Popen[str]) -> list[dict[str, Any]]:
    """Load the page in a headless Chromium during the run; its updates after the run."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1280,800"):
        opts.add_argument(arg)
    driver = webdriver.Chrome(options=opts, service=Service(CHROMEDRIVER))
    try:
        driver.get(page_url)
        assert proc.stderr is not None
        proc.wait(timeout=300)  # the page keeps what it received after the servers stop
        return list(driver.execute_script("return window.canarmUpdates"))
    finally:
        driver.quit()


@pytest.mark.crossprocess
def test_the_foxglove_websocket_serves_the_runs_topics(live_run: _LiveRun) -> None:
    assert live_run.returncode == 0, live_run.stderr
    assert live_run.ws_server_info["op"] == "serverInfo"
    assert {"/arm/state", "/arm/reference", "/arm/torque", "/arm/error", "/drives/state"} <= (
        live_run.ws_topics
    )
    op, sub, _ = live_run.ws_header
    assert (op, sub) == (0x01, 7)
    state = live_run.ws_state
    trace = _trace(live_run.out)
    k = round(state["t"] * 1000)
    assert (state["q1_meas"], state["q2_meas"]) == (trace["q1_meas"][k], trace["q2_meas"][k])


@pytest.mark.crossprocess
def test_the_page_shows_every_update_as_trace_csv_has_it(live_run: _LiveRun) -> None:
    if live_run.updates is None:
        pytest.skip(live_run.browser_skip or "no browser")
    assert live_run.returncode == 0, live_run.stderr
    updates = live_run.updates
    assert len(updates) >= 20, updates
    span_s = (updates[-1]["wall_ms"] - updates[0]["wall_ms"]) / 1000.0
    rate = (len(updates) - 1) / span_s
    assert rate >= MIN_RATE_PER_S, f"{len(updates)} updates over {span_s:.2f} s"
    trace = _trace(live_run.out)
    ts = [u["t"] for u in updates]
    assert ts == sorted(ts) and len(set(ts)) == len(ts)
    for u in updates:
        k = round(u["t"] * 1000)
        assert abs(trace["t"][k] - u["t"]) < 1e-6  # trace.csv writes t to the microsecond
        assert (u["q1_meas"], u["q2_meas"]) == (trace["q1_meas"][k], trace["q2_meas"][k]), u
    metrics = json.loads((live_run.out / "metrics.json").read_text())
    view = metrics["live_view"]
    assert view["sent"] >= len(updates) and view["failed"] == 0
    assert f"canarm: live view: {view['sent']} updates sent, {view['dropped']} dropped" in (
        live_run.stderr
    )


@pytest.mark.crossprocess
def test_trace_csv_is_byte_identical_without_the_live_view(
    live_run: _LiveRun, tmp_path: Path
) -> None:
    assert live_run.returncode == 0, live_run.stderr
    out = tmp_path / "plain"
    done = subprocess.run(
        [*CANARM, "play", "--out", str(out), *RUN_ARGS],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert (out / "trace.csv").read_bytes() == (live_run.out / "trace.csv").read_bytes()
    assert "live_view" not in json.loads((out / "metrics.json").read_text())


def _trace(out: Path) -> dict[str, np.ndarray]:
    from host.run.output import read_trace

    return read_trace(out / "trace.csv")
