"""A minimal host for canarm's drive emulator, written as someone else would: python-can,
cantools and ``dbc/canarm.dbc`` only. The protocol it speaks: docs/lockstep-protocol.md.

    canarm-drive --channel ff11::c4a2:77 --port 47001 &
    python docs/examples/foreign_host.py --channel ff11::c4a2:77 --port 47001 --torques 0.5,0

It finds the drives, resets the simulation, brings the axes to closed-loop torque control,
then sends torques for N cycles, stepping in lockstep (or at a fixed period in real time).
Estimates are what CANSimple sends: turns and turns/s at the motor; torques are Nm at the motor.
"""

from __future__ import annotations

import argparse
import random
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import can
import cantools

__all__ = ["DBC_PATH", "Estimates", "ForeignHost", "ProtocolError", "main"]

DBC_PATH = Path(__file__).resolve().parents[2] / "dbc" / "canarm.dbc"
IDLE, CLOSED_LOOP, TORQUE, PASSTHROUGH = 1, 8, 1, 1  # Axis_State, Control_Mode, Input_Mode
OK, MISSING_COMMANDS, REFUSED = 0, 1, {2: "OUT_OF_SEQUENCE", 3: "NOT_LOCKSTEP"}
REPUBLISH = 0x1
ENC = "Get_Encoder_Estimates"
ANSWER = (ENC, "Sim_Truth", "Heartbeat")  # what a step's answer holds

Estimates = dict[int, tuple[float, float, bytes]]
"""Per node: (position turns, velocity turns/s, the frame's 8 data bytes)."""
Received = tuple[str, int | None, dict[str, Any], bytes]
"""(kind: DBC name less ``Axis0_``, node or None, signals, data); kind "" if not for us."""
_NOT_OURS: Received = ("", None, {}, b"")


class ProtocolError(RuntimeError):
    """The emulator refused, or stopped answering."""


class ForeignHost:
    def __init__(self, bus: can.BusABC, nodes: Sequence[int] = (0, 1), dbc: Path = DBC_PATH):
        self.bus, self.nodes = bus, tuple(nodes)
        db = cantools.database.load_file(str(dbc))
        assert isinstance(db, cantools.database.can.Database)
        self.db = db
        self.by_id: dict[tuple[int, bool], tuple[Any, int | None]] = {}
        for m in self.db.messages:  # node N's frames: node 0's layout at its id | N << 5
            if "Axis0_" in m.name:
                for n in self.nodes:
                    self.by_id[(m.frame_id | n << 5, m.is_extended_frame)] = (m, n)
            elif m.name.startswith("Sim_") and "_Axis" not in m.name:
                self.by_id[(m.frame_id, True)] = (m, None)
        self.commands = 0  # drive commands sent since the last Sim_Step: its N_Commands
        self.torques = [0.0] * len(self.nodes)
        self.step_index = self.retries = self.encoder_frames = 0
        self.heartbeats: dict[int, dict[str, Any]] = {}
        self.latest: Estimates = {}
        self.heard = time.monotonic()  # when the emulator last sent anything
        self._halt = threading.Event()

    def send(self, name: str, node: int | None = None, **signals: float) -> None:
        m = self.db.get_message_by_name(name)
        frame_id, extended = m.frame_id | (node or 0) << 5, m.is_extended_frame
        self.bus.send(
            can.Message(arbitration_id=frame_id, data=m.encode(signals), is_extended_id=extended)
        )
        self.commands += not m.is_extended_frame

    def recv(self, timeout: float) -> Received | None:
        """One frame (None if none came within ``timeout``), decoded if the emulator's."""
        msg = self.bus.recv(timeout)
        if msg is None:
            return None
        m, node = self.by_id.get((msg.arbitration_id, msg.is_extended_id), (None, None))
        if m is None or msg.is_remote_frame or "Host" in m.senders:
            return _NOT_OURS
        try:
            signals = m.decode(data := bytes(msg.data), decode_choices=False)
        except (cantools.database.DecodeError, ValueError):
            return _NOT_OURS
        self.heard, kind = time.monotonic(), m.name.replace("Axis0_", "")
        if kind == "Heartbeat" and node is not None:
            self.heartbeats[node] = signals
        elif kind == ENC and node is not None:
            self.latest[node] = (signals["Pos_Estimate"], signals["Vel_Estimate"], data)
            self.encoder_frames += 1
        return kind, node, signals, data

    def wait_for(self, want: Callable[[Received], bool], timeout: float) -> Received | None:
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            if (got := self.recv(left)) is not None and want(got):
                return got
        return None

    def ask_heartbeats(self, wait_s: float = 0.1) -> dict[int, Any]:
        """Each node's Axis_State, from fresh heartbeats asked for with RTR frames."""
        self.heartbeats.clear()
        for n in self.nodes:
            heartbeat = n << 5 | 1
            self.bus.send(
                can.Message(
                    arbitration_id=heartbeat, is_extended_id=False, is_remote_frame=True, dlc=8
                )
            )
        self.wait_for(lambda _: self.heartbeats.keys() >= set(self.nodes), wait_s)
        return {n: self.heartbeats.get(n, {}).get("Axis_State") for n in self.nodes}

    def find_drives(self, timeout_s: float = 10.0) -> None:
        """Wait until every node answers a heartbeat RTR."""
        deadline = time.monotonic() + timeout_s
        while None in self.ask_heartbeats().values():
            if time.monotonic() > deadline:
                raise ProtocolError(f"drives absent: heard only {sorted(self.heartbeats)}")

    def reset(self, q0_rad: Sequence[float], dq0_rad_s: Sequence[float], seed: int = 0) -> None:
        token = random.getrandbits(32)
        for _ in range(3):
            for n, q, dq in zip(self.nodes, q0_rad, dq0_rad_s, strict=True):
                self.send("Sim_Axis0_Init", n, Joint_Pos=q, Joint_Vel=dq)
            self.send("Sim_Reset", Token=token, Seed=seed)
            ack = self.wait_for(lambda r: r[0] == "Sim_Reset_Ack" and r[2]["Token"] == token, 0.7)
            if ack is not None and ack[2]["Status"] != OK:
                raise ProtocolError("the emulator refused the reset")
            if ack is not None:
                self.commands = self.step_index = 0  # the emulator counts afresh from here
                return
        raise ProtocolError("no Sim_Reset_Ack: is the bus a simulation?")

    def bring_up(self, timeout_s: float = 2.0) -> None:
        """Torque mode, passthrough, closed loop: sent again (each is idempotent) until the
        heartbeats confirm it."""
        deadline = time.monotonic() + timeout_s
        while True:
            for n in self.nodes:
                self.send("Axis0_Clear_Errors", n, Identify=0)
                self.send(
                    "Axis0_Set_Controller_Mode", n, Control_Mode=TORQUE, Input_Mode=PASSTHROUGH
                )
                self.send("Axis0_Set_Input_Torque", n, Input_Torque=0.0)
                self.send("Axis0_Set_Axis_State", n, Axis_Requested_State=CLOSED_LOOP)
            if all(state == CLOSED_LOOP for state in self.ask_heartbeats().values()):
                return
            if time.monotonic() > deadline:
                raise ProtocolError(f"drives not in closed loop: {self.heartbeats}")

    def idle(self) -> None:
        for n in self.nodes:
            self.send("Axis0_Set_Axis_State", n, Axis_Requested_State=IDLE)

    def send_torques(self, torques_nm: Sequence[float]) -> None:
        for n, tau in zip(self.nodes, torques_nm, strict=True):
            self.send("Axis0_Set_Input_Torque", n, Input_Torque=tau)
        self.torques = list(torques_nm)

    def step(self, dt_us: int = 1000, peer_timeout_s: float = 1.5) -> Estimates:
        """Run the next lockstep step; its encoder estimates. A lost or incomplete answer is
        asked for again (same index: the emulator republishes), MISSING_COMMANDS resends the
        torques; ProtocolError on a refusal or an emulator silent for ``peer_timeout_s``."""
        k, n, flags, attempt, began = self.step_index + 1, self.commands, 0, 0, time.monotonic()
        while True:
            self.send("Sim_Step", Step_Index=k, Dt_Us=dt_us, N_Commands=min(n, 255), Flags=flags)
            self.commands = 0
            status, segment = self._answer(k, min(1.0, 0.02 * 2**attempt))
            if status == OK:
                self.step_index = k
                enc = [(node, s, d) for (kind, node), (s, d) in segment.items() if kind == ENC]
                return {node: (s["Pos_Estimate"], s["Vel_Estimate"], d) for node, s, d in enc}
            if status in REFUSED:
                raise ProtocolError(f"the emulator refused step {k}: {REFUSED[status]}")
            if status == MISSING_COMMANDS:  # setpoints are idempotent: send them again
                self.send_torques(self.torques)
                n = self.commands
            if time.monotonic() - max(self.heard, began) > peer_timeout_s:
                raise ProtocolError(f"step {k}: nothing from the emulator for {peer_timeout_s} s")
            flags, attempt, self.retries = REPUBLISH, attempt + 1, self.retries + 1

    def _answer(self, k: int, timeout: float) -> tuple[int | None, dict[Any, Any]]:
        """Step ``k``'s Sim_Step_Done status and the frames before it; status None if it did
        not come in time or frames it counts are missing."""
        segment: dict[tuple[str, int | None], tuple[dict[str, Any], bytes]] = {}
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            kind, node, signals, data = self.recv(left) or _NOT_OURS
            if kind == "Sim_Step_Done" and signals["Step_Index"] == k:
                complete = signals["Status"] != OK or len(segment) >= signals["N_Frames"]
                return (signals["Status"] if complete else None), segment
            if kind == "Sim_Step_Done":
                segment = {}  # an earlier step's answer (a late retry's): not ours
            elif kind in ANSWER:
                segment[(kind, node)] = (signals, data)
        return None, segment

    def run_realtime(self, torques: Sequence[Sequence[float]], period_s: float) -> list[Estimates]:
        """Real time: each cycle's torques at a fixed period; per cycle, the newest cyclic
        encoder estimates received before its torques went out."""
        feedback: list[Estimates] = []
        start = time.monotonic()
        for i, tau in enumerate(torques):
            while (left := start + i * period_s - time.monotonic()) > 0:
                self.recv(left)
            while self.recv(0.0) is not None:
                pass
            feedback.append(dict(self.latest))
            self.send_torques(tau)
        return feedback

    def start_keepalive(self, period_s: float = 0.1) -> None:
        """Sim_Host_Alive from a thread: a standalone emulator then waits for a busy host."""
        m, sender = self.db.get_message_by_name("Sim_Host_Alive"), random.getrandbits(32)

        def run() -> None:
            while not self._halt.wait(period_s):
                data = m.encode({"Sender_Id": sender, "Step_Index": self.step_index})
                try:
                    self.bus.send(can.Message(arbitration_id=m.frame_id, data=data, dlc=8))
                except can.CanError:
                    pass  # the main thread's own sends report a broken bus

        threading.Thread(target=run, daemon=True).start()

    def stop_keepalive(self) -> None:
        self._halt.set()


def _floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",")]


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="A minimal foreign host for canarm-drive.")
    p.add_argument("--interface", default="canarm_udp", help="python-can interface")
    p.add_argument("--channel", default="ff11::c4a2:1", help="canarm_udp: an ff11:: group")
    p.add_argument("--port", type=int, default=43113, help="udp port (canarm_udp, udp_multicast)")
    p.add_argument("--bitrate", type=int)
    p.add_argument("--nodes", default="0,1")
    p.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep")
    p.add_argument("--cycles", type=int, default=1000)
    p.add_argument("--dt-us", type=int, default=1000, help="step length or period, us")
    p.add_argument("--torques", default="0,0", help="motor torques (Nm) every cycle, per node")
    p.add_argument("--q0", default="0,0", help="initial joint angles (rad), per node")
    p.add_argument("--seed", type=int, default=0, help="0: the emulator's own")
    p.add_argument("--find-timeout", type=float, default=10.0, help="s to wait for the drives")
    a = p.parse_args(argv)
    config: dict[str, Any] = {"interface": a.interface, "channel": a.channel}
    if a.interface in ("canarm_udp", "udp_multicast"):
        config["port"] = a.port
    if a.bitrate:
        config["bitrate"] = a.bitrate
    nodes, tau = [int(x) for x in a.nodes.split(",")], _floats(a.torques)
    with can.Bus(**config) as bus:
        host = ForeignHost(bus, nodes)
        host.find_drives(a.find_timeout)
        host.reset(_floats(a.q0), [0.0] * len(nodes), a.seed)
        host.bring_up()
        try:
            if a.mode == "lockstep":
                host.start_keepalive()
                feedback = []
                for _ in range(a.cycles):
                    host.send_torques(tau)
                    feedback.append(host.step(a.dt_us))
            else:
                feedback = host.run_realtime([tau] * a.cycles, a.dt_us * 1e-6)
        finally:
            host.stop_keepalive()
            host.idle()
    for node, (pos, vel, _) in sorted(feedback[-1].items()):
        print(f"node {node}: position {pos:.6f} turns, velocity {vel:.6f} turns/s")
    print(f"{a.cycles} cycles, {host.encoder_frames} encoder frames, {host.retries} retries")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
