"""``canarm play --live``: the run's channels streamed while it plays.

One data path: foxglove-sdk's WebSocket server (Foxglove's own protocol, 127.0.0.1 only)
carries the run's per-cycle topics (``host.run.channels``, the same as ``run.mcap``'s); a
small HTTP server (stdlib, 127.0.0.1 only, a port of its own) serves a page that is itself
a client of that WebSocket server, for users without Foxglove, and ``/info.json`` (the arm's
link lengths, the WebSocket's address). The publisher thread takes view frames from the
loop's observer (``host.live.mailbox``), encodes them and logs them on the channels; a
failure there is counted, never raised into the loop.
"""

from __future__ import annotations

import json
import threading
from collections.abc import MutableMapping, Sequence
from dataclasses import asdict, dataclass
from importlib import resources
from typing import TYPE_CHECKING, Any

from dbc import AxisState
from host.arm.model import ArmParams
from host.config import HostConfig
from host.controllers.guard import controller_name
from host.errors import CanarmError
from host.live.mailbox import VIEW_PERIOD_S, ViewFrame, ViewObserver
from host.run.channels import (
    CYCLE_TOPICS,
    TOPIC_REFERENCE,
    TOPIC_STATE,
    TOPIC_TORQUE,
    controller_message,
    controller_schema,
    controller_topic,
    cycle_messages,
    drives_message,
    drives_schema,
    schema,
)

if TYPE_CHECKING:  # both loaded when a view starts, never by the CLI's own start-up
    from http.server import ThreadingHTTPServer

    import foxglove

__all__ = ["DEFAULT_WS_PORT", "LIVE_HOST", "LiveStats", "LiveView", "live_view"]

LIVE_HOST = "127.0.0.1"
"""Both servers bind here only: the run's data never leaves this machine."""

DEFAULT_WS_PORT = 8765
"""Foxglove's own default for a WebSocket connection (0: any free port)."""
TOPIC_DRIVES = "/drives/state"
DRIVES_EVERY_S = 1.0
"""The drives' states are sent when they change, else once per simulated second."""
TOPIC_PAGE = "/live/page"
"""What the page draws of an update, in one message: a message costs a browser more than its
bytes (measured in docs/live-view.md), and the page's CPU is what a lockstep run pays."""
_PAGE_FILES = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/live.js": ("live.js", "text/javascript; charset=utf-8"),
}


@dataclass(frozen=True, slots=True)
class LiveStats:
    """What the live view did: view frames sent, dropped (replaced before they were sent,
    or not posted), failed (an encoding or sending error, counted and skipped)."""

    sent: int
    dropped: int
    failed: int
    period_s: float
    ws_url: str
    page_url: str

    def summary_line(self) -> str:
        failed = f", {self.failed} failed" if self.failed else ""
        return f"canarm: live view: {self.sent} updates sent, {self.dropped} dropped{failed}"

    def as_metrics(self) -> dict[str, Any]:
        return asdict(self)


class LiveView:
    """The two servers and the publisher thread; ``observer`` goes to ``run_session``.

    Starting raises CanarmError (one line) when a server cannot start (a port in use)."""

    def __init__(
        self,
        arm: ArmParams,
        node_ids: Sequence[int],
        controller: str,
        ws_port: int | None = None,
        http_port: int = 0,
    ) -> None:
        self.observer = ViewObserver(VIEW_PERIOD_S)
        self._controller = controller
        self._node_ids = list(node_ids)
        import foxglove

        ws_port = DEFAULT_WS_PORT if ws_port is None else ws_port
        self._context = foxglove.Context()  # our channels only: no other sink sees them
        try:
            self._ws = foxglove.start_server(
                name="canarm", host=LIVE_HOST, port=ws_port, context=self._context
            )
        except Exception as exc:  # foxglove raises RuntimeError("FoxgloveError: ...")
            why = str(exc).removeprefix("FoxgloveError: ")
            raise CanarmError(
                f"--live: cannot serve Foxglove's WebSocket on {LIVE_HOST}:{ws_port}: {why}"
            ) from None
        self.ws_url = f"ws://{LIVE_HOST}:{self._ws.port}"
        try:
            self._channels = {
                topic: foxglove.Channel(
                    topic, schema=schema(topic), message_encoding="json", context=self._context
                )
                for topic in CYCLE_TOPICS
            }
            self._channels[TOPIC_DRIVES] = foxglove.Channel(
                TOPIC_DRIVES,
                schema=drives_schema(self._node_ids),
                message_encoding="json",
                context=self._context,
            )
            self._channels[TOPIC_PAGE] = foxglove.Channel(
                TOPIC_PAGE,
                schema=page_schema(self._node_ids),
                message_encoding="json",
                context=self._context,
            )
            info = {
                "l1_m": arm.l1_m,
                "l2_m": arm.l2_m,
                "ws_url": self.ws_url,
                "topics": [*CYCLE_TOPICS, TOPIC_DRIVES, TOPIC_PAGE],
                "controller_topic": controller_topic(controller),
                "nodes": self._node_ids,
            }
            self._http = _serve_page(http_port, json.dumps(info).encode())
        except OSError as exc:
            self._ws.stop()
            raise CanarmError(
                f"--live: cannot serve the live page on {LIVE_HOST}:{http_port}: "
                f"{exc.strerror or exc}"
            ) from None
        except Exception:
            self._ws.stop()
            raise
        self.page_url = f"http://{LIVE_HOST}:{self._http.server_address[1]}/"
        self._controller_channel: foxglove.Channel | None = None
        self._drives_sent: dict[int, AxisState | int | None] | None = None
        self._drives_sent_t = -float("inf")
        self._stopping = threading.Event()
        self._stats: LiveStats | None = None
        self.failed = 0
        self._http_thread = threading.Thread(
            target=self._http.serve_forever, name="canarm-live-http", daemon=True
        )
        self._publisher = threading.Thread(
            target=self._publish_loop, name="canarm-live-publisher", daemon=True
        )
        self._http_thread.start()
        self._publisher.start()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def line(self) -> str:
        """The one line that tells the user where to look."""
        return f"canarm: live view at {self.page_url} (Foxglove: {self.ws_url})"

    def stop(self) -> LiveStats:
        """Stop publishing and serving; what was sent and dropped. Idempotent."""
        if self._stats is not None:
            return self._stats
        self._stopping.set()
        self._publisher.join(timeout=2.0)
        if self._http_thread.is_alive():
            self._http.shutdown()
            self._http.server_close()
        self._ws.stop()
        o = self.observer
        pending = 1 if o.pending() else 0  # posted, never taken: dropped too
        self._stats = LiveStats(
            sent=o.taken - self.failed,
            dropped=o.dropped + pending,
            failed=self.failed,
            period_s=o.period_s,
            ws_url=self.ws_url,
            page_url=self.page_url,
        )
        return self._stats

    def stop_into(self, metrics: MutableMapping[str, Any]) -> str:
        """Stop; note the figures in a run's metrics (``live_view``); the summary line."""
        stats = self.stop()
        metrics["live_view"] = stats.as_metrics()
        return stats.summary_line()

    def _publish_loop(self) -> None:
        while not self._stopping.is_set():
            frame = self.observer.take(0.1)
            if frame is None:
                continue
            try:
                self._publish(frame)
            except Exception:  # a view frame lost, never the run
                self.failed += 1

    def _publish(self, frame: ViewFrame) -> None:
        rec, k = frame.rec, frame.k
        log_time_ns = int(float(rec.wall_t[k]) * 1e9)
        messages = cycle_messages(rec, k)
        for topic, msg in messages.items():
            self._channels[topic].log(msg, log_time=log_time_ns)
        states = {
            node: None if s is None else _axis_state(s[0]) for node, s in frame.states.items()
        }
        t = float(rec.t[k])
        drives = drives_message(t, states)
        if states != self._drives_sent or t - self._drives_sent_t >= DRIVES_EVERY_S:
            self._channels[TOPIC_DRIVES].log(drives, log_time=log_time_ns)
            self._drives_sent, self._drives_sent_t = states, t
        page = {
            "t": t,
            "state": messages[TOPIC_STATE],
            "reference": messages[TOPIC_REFERENCE],
            "torque": messages[TOPIC_TORQUE],
            "drives": drives,
        }
        self._channels[TOPIC_PAGE].log(page, log_time=log_time_ns)
        diagnostics = dict(rec.diagnostics)  # the loop may add a signal at its first cycle
        if diagnostics:
            if self._controller_channel is None:
                import foxglove

                shapes = {key: tuple(arr.shape[1:]) for key, arr in diagnostics.items()}
                self._controller_channel = foxglove.Channel(
                    controller_topic(self._controller),
                    schema=controller_schema(self._controller, shapes),
                    message_encoding="json",
                    context=self._context,
                )
            self._controller_channel.log(
                controller_message(t, diagnostics, k), log_time=log_time_ns
            )


def live_view(
    config: HostConfig, controller: object, live: bool, ws_port: int | None
) -> LiveView | None:
    """The live view of a run of ``controller`` if ``--live`` or ``--live-port`` asked for
    one, started (its servers listening; CanarmError if one cannot start), else None."""
    if not live and ws_port is None:
        return None
    nodes = [j.node_id for j in config.joints]
    return LiveView(config.arm, nodes, controller_name(controller), ws_port)


def page_schema(node_ids: Sequence[int]) -> dict[str, Any]:
    """The schema of :data:`TOPIC_PAGE`: one update's state, reference, torques and drives,
    each as its own topic's message."""
    return {
        "title": "canarm.live.page",
        "type": "object",
        "properties": {
            "t": {"type": "number", "description": "simulated time of the cycle (s)"},
            "state": schema(TOPIC_STATE),
            "reference": schema(TOPIC_REFERENCE),
            "torque": schema(TOPIC_TORQUE),
            "drives": drives_schema(node_ids),
        },
    }


def _axis_state(value: int) -> AxisState | int:
    try:
        return AxisState(value)
    except ValueError:
        return value


def _serve_page(port: int, info: bytes) -> ThreadingHTTPServer:
    from http import HTTPStatus
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    page = resources.files("host.live") / "page"
    files = {
        path: ((page / name).read_bytes(), ctype) for path, (name, ctype) in _PAGE_FILES.items()
    }
    files["/info.json"] = (info, "application/json")

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            body, ctype = files.get(self.path.split("?", 1)[0], (b"not found\n", ""))
            status = HTTPStatus.OK if ctype else HTTPStatus.NOT_FOUND
            self.send_response(status)
            self.send_header("Content-Type", ctype or "text/plain; charset=utf-8")
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, format: str, *args: Any) -> None:  # quiet: the run's stderr
            return

    server = ThreadingHTTPServer((LIVE_HOST, port), Handler)
    server.daemon_threads = True
    return server
