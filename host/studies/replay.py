"""``canarm replay``: play a recorded run's host frames into a fresh emulator, in lockstep, and
check that it answers with exactly the frames recorded.

The determinism test of a firmware-in-the-loop bench: the same scenario, seed and host
commands must give the same drive traffic bit for bit. Every frame the host sent (``T`` in
``bus.log``; a run.mcap's ``/can/frames`` holds the same frames and replays the same) is
sent again in the recorded order; after each ``Sim_Reset`` and ``Sim_Step`` the emulator's
answer (its frames up to ``Sim_Reset_Ack`` / ``Sim_Step_Done``) is compared, frame by frame
(identifier and payload), with the answer recorded for that reset or step (heartbeats
included for steps, where they follow simulated time; not for resets, where a heartbeat is
a late answer to a presence request).
When a step was asked for more than once in the recording (a retry on a lossy bus), the
last answer is the one compared. The first difference is reported.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import can

from dbc import (
    HOST_MESSAGES,
    Codec,
    CodecError,
    Frame,
    Heartbeat,
    RemoteRequest,
    SimReset,
    SimResetAck,
    SimStep,
    SimStepDone,
)
from dbc.ids import CMD_HEARTBEAT
from dbc.transport.mcap import McapReader
from dbc.transport.message import frame_from_message, message_from_frame
from host.drives.bus import open_bus
from host.drives.spawn import EmulatorProcess, fresh_local_bus
from host.errors import CanarmError

__all__ = ["ReplayResult", "replay"]

Key = tuple[int, bytes]


@dataclass(frozen=True, slots=True)
class ReplayResult:
    resets: int
    steps: int
    frames_compared: int
    first_divergence: str | None

    @property
    def identical(self) -> bool:
        return self.first_divergence is None


def _read(log: Path) -> list[can.Message]:
    """The recorded frames: a bus log python-can reads, or a run.mcap's ``/can/frames``."""
    try:
        if log.suffix.lower() == ".mcap":
            with McapReader(log) as reader:
                return list(reader)
        return list(can.LogReader(str(log)))
    except (OSError, ValueError) as exc:
        raise CanarmError(f"cannot read bus log {log}: {exc}") from None


def _recorded_answers(
    messages: list[can.Message], codec: Codec
) -> dict[tuple[str, int], list[Key]]:
    """The drive frames that answered each reset (by token) and step (by index).

    A step's answer ends with its Sim_Step_Done, which counts the frames before it: the
    answer is those last ``n_frames`` frames received since the previous answer ended (a
    retry's request can be logged in the middle of an answer that was already on its way,
    so a retry of the same step does not start a new one). A complete answer wins over an
    incomplete one (frames lost on the way); every complete answer to a step is the same.
    """
    answers: dict[tuple[str, int], list[Key]] = {}
    complete: set[int] = set()
    pending: list[Key] = []
    n_sent = 0
    asked: int | None = None
    for msg in messages:
        try:
            decoded = codec.decode(frame_from_message(msg))
        except CodecError:
            decoded = None
        if not msg.is_rx:
            n_sent += 1
            if isinstance(decoded, SimReset) or (
                isinstance(decoded, SimStep) and decoded.step_index != asked
            ):
                pending = []  # an answer is what follows the request
            if isinstance(decoded, SimStep):
                asked = decoded.step_index
            continue
        if isinstance(decoded, SimStepDone):
            k, n = decoded.step_index, decoded.n_frames
            done = (msg.arbitration_id, bytes(msg.data))
            if len(pending) >= n:
                answers[("step", k)] = (pending[len(pending) - n :] if n else []) + [done]
                complete.add(k)
            elif k not in complete:
                answers[("step", k)] = pending + [done]
            pending = []
        elif isinstance(decoded, SimResetAck):
            # A reset answers with feedback and the ack; a heartbeat seen meanwhile is a late
            # answer to a presence request (RTR), whose timing no replay can repeat.
            answer = [k for k in pending if not _is_heartbeat(k[0])]
            answers[("reset", decoded.token)] = answer + [(msg.arbitration_id, bytes(msg.data))]
            pending = []
        else:
            pending.append((msg.arbitration_id, bytes(msg.data)))
    if n_sent == 0:
        raise CanarmError("the bus log has no host frames (T) to replay")
    return answers


def _own_frames(messages: list[can.Message]) -> Iterator[can.Message]:
    for msg in messages:
        if not msg.is_rx:
            yield msg


def replay(log: Path, scenario: str, seed: int, out: Path, timeout_s: float = 2.0) -> ReplayResult:
    """Replay ``log`` into a fresh lockstep emulator running ``scenario`` with ``seed``."""
    codec = Codec()
    messages = _read(log)
    recorded = _recorded_answers(messages, codec)
    local = fresh_local_bus()
    args = [*local.cli_args(), "--scenario", scenario, "--mode", "lockstep", "--idle-timeout", "30"]
    if seed:
        args += ["--seed", str(seed)]
    out.mkdir(parents=True, exist_ok=True)
    # Steps that kept their truth off the bus then are answered the same way now.
    args += ["--truth-record", str(out / "replay-truth.csv")]
    resets = compared = 0
    stepped: set[int] = set()  # a step asked for again (a retry) is compared again, counted once
    with EmulatorProcess(args, out / "replay-emulator.log") as emulator:
        bus = open_bus("udp_multicast", local.group, None, local.port)
        try:
            _wait_for_emulator(bus, emulator)
            for msg in _own_frames(messages):
                frame = frame_from_message(msg)
                bus.send(message_from_frame(frame))
                decoded = codec.decode(frame)
                if isinstance(decoded, RemoteRequest):
                    _await_reply(bus, msg.arbitration_id)  # as the recording host did
                    continue
                if isinstance(decoded, SimStep):
                    key: tuple[str, int] = ("step", decoded.step_index)
                elif isinstance(decoded, SimReset):
                    key = ("reset", decoded.token)
                else:
                    continue
                got = _collect(bus, codec, key, timeout_s, emulator)
                want = recorded.get(key)
                if want is None:
                    continue  # the recording ends without this answer (an interrupted run)
                if key[0] == "step" and got[-1] != want[-1] and _is_not_ok(codec, got[-1]):
                    continue  # e.g. MISSING_COMMANDS in the recording too: the retry follows
                if got != want:
                    return ReplayResult(resets, len(stepped), compared, _describe(key, want, got))
                compared += len(got)
                resets += key[0] == "reset"
                if key[0] == "step":
                    stepped.add(key[1])
        finally:
            bus.shutdown()
    return ReplayResult(resets, len(stepped), compared, None)


def _is_not_ok(codec: Codec, key: Key) -> bool:
    done = codec.decode(Frame(key[0], key[1], True))
    return isinstance(done, SimStepDone) and done.status != 0


def _wait_for_emulator(bus: can.BusABC, emulator: EmulatorProcess) -> None:
    """Until node 0 answers a heartbeat request (RTR), the way a host judges a drive present."""
    deadline = time.monotonic() + 20.0
    request = can.Message(arbitration_id=0x001, is_extended_id=False, is_remote_frame=True, dlc=8)
    while time.monotonic() < deadline:
        if not emulator.alive():
            raise CanarmError(f"the emulator exited: {emulator.log_tail()}")
        bus.send(request)
        if _await_reply(bus, 0x001, 0.1):
            return
    raise CanarmError("the emulator did not start within 20 s")


def _await_reply(bus: can.BusABC, arbitration_id: int, timeout_s: float = 0.5) -> bool:
    """Consume frames until the data frame answering an RTR on ``arbitration_id``."""
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        msg = bus.recv(left)
        if msg is not None and msg.arbitration_id == arbitration_id and not msg.is_remote_frame:
            return True
    return False


def _collect(
    bus: can.BusABC,
    codec: Codec,
    key: tuple[str, int],
    timeout_s: float,
    emulator: EmulatorProcess,
) -> list[Key]:
    """The emulator's frames up to the answer for ``key`` (our own echoes skipped)."""
    frames: list[Key] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = bus.recv(0.05)
        if msg is None:
            if not emulator.alive():
                raise CanarmError(f"the emulator exited: {emulator.log_tail()}")
            continue
        try:
            decoded = codec.decode(frame_from_message(msg))
        except CodecError:
            decoded = None
        if _from_host(decoded) or (key[0] == "reset" and isinstance(decoded, Heartbeat)):
            continue
        frames.append((msg.arbitration_id, bytes(msg.data)))
        if key[0] == "step" and isinstance(decoded, SimStepDone) and decoded.step_index == key[1]:
            return frames
        if key[0] == "reset" and isinstance(decoded, SimResetAck) and decoded.token == key[1]:
            return frames
    raise CanarmError(f"no answer to {key[0]} {key[1]} within {timeout_s:g} s")


def _is_heartbeat(arbitration_id: int) -> bool:
    return arbitration_id <= 0x7FF and arbitration_id & 0x1F == CMD_HEARTBEAT


def _from_host(decoded: object) -> bool:
    return isinstance(decoded, HOST_MESSAGES)


def _describe(key: tuple[str, int], want: list[Key], got: list[Key]) -> str:
    for i, (w, g) in enumerate(zip(want, got, strict=False)):
        if w != g:
            return (
                f"{key[0]} {key[1]}, frame {i + 1}: recorded {w[0]:X}#{w[1].hex().upper()}, "
                f"replayed {g[0]:X}#{g[1].hex().upper()}"
            )
    return f"{key[0]} {key[1]}: recorded {len(want)} frames, replayed {len(got)}"
