"""How the emulator's drives take each CANSimple frame that reaches them, which drives a frame
reaches (node IDs change at run time), and the record of the frames they ignore.

The core hands every CANSimple message here. A frame reaches the drive whose node ID it
carries (``by_node``: Address and writes of ``axis0.config.can.node_id`` move a drive), and a
host's command to the broadcast node 0x3F reaches every drive, as on ODrive 0.6.9+ (Estop,
Clear_Errors, Reboot, Set_Axis_State, ...; ``can_enumerate.py`` sends Address, Clear_Errors
and Reboot there); of the requests only Address is answered there. A host's command is
applied (``slots.COMMANDS``; RxSdo and Reboot through :mod:`.sdo`, Address here), a request
answered (``slots.TELEMETRY``, an Address request with the drive's node and serial number).
Whatever a drive ignores is recorded once per (node, message, reason) and counted, never
dropped silently: ``on_first`` gets one log line the first time, ``entries`` feeds the
emulator's summary. The messages and
reasons: docs/cansimple.md, docs/endpoints.md.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from dbc import (
    BROADCAST_NODE_ID,
    Address,
    Codec,
    Frame,
    Message,
    Reboot,
    RemoteRequest,
    RxSdo,
    ids,
)

from .endpoint_table import NODE_ID_UNADDRESSED, CanSettings
from .sdo import DriveSystem, tx_sdo
from .slots import COMMANDS, UNANSWERED, AxisSlot, apply_command, drive_keys, telemetry_frame

__all__ = ["BROADCAST", "BROADCAST_TAKEN", "DRIVE_ONLY", "CanSimpleFrames", "Ignored"]

DRIVE_ONLY = "a message only drives send"
"""Why a drive ignores, say, a Heartbeat frame someone sent with its node ID."""
BROADCAST = "a request to node 0x3F: only Address is answered there"
"""Why the drives ignore a request (other than Address) sent to the broadcast node 0x3F:
ODrive documents broadcast commands and Address discovery, no other answer."""
BROADCAST_TAKEN = frozenset(COMMANDS)
"""The commands a broadcast to node 0x3F carries to every drive (and the Address request):
every host command, as ODrive 0.6.9+ receives node 0x3F as its own (CHL 0.6.9)."""


@dataclass(frozen=True, slots=True)
class Ignored:
    """One kind of frame a drive ignored: its node, the message (DBC name), and why."""

    node_id: int
    message: str
    reason: str

    def line(self) -> str:
        """The log line of its first occurrence."""
        return (
            f"canarm-drive: node {self.node_id} ignores {self.message} ({self.reason}); "
            "the summary counts any further ones"
        )


class CanSimpleFrames:
    """The drives' side of CANSimple: who hears a frame, commands applied, requests
    answered, the rest recorded."""

    def __init__(
        self,
        codec: Codec,
        slots: list[AxisSlot],
        config_dir: Path | None = None,
        default_can: CanSettings | None = None,
        on_reboot: Callable[[AxisSlot], None] | None = None,
    ) -> None:
        self.codec = codec
        self._slots = slots
        self.by_node: dict[int, AxisSlot] = {s.node_id: s for s in slots if s.addressed}
        """The addressed drives by their node ID now (the core's lookups use this dict)."""
        self.system = DriveSystem(config_dir, default_can or CanSettings(), self._renumber)
        """SDO access, save/erase/reboot (``on_reboot``: re-prime a rebooted axis)."""
        self.system.on_reboot = on_reboot
        self.counts: dict[Ignored, int] = {}
        """How often each kind of ignored frame came, in order of first occurrence."""
        self.on_first: Callable[[str], None] | None = None
        """Called with :meth:`Ignored.line` the first time a kind of frame is ignored."""
        self.on_nodes_changed: Callable[[tuple[int, ...]], None] | None = None
        """Called with the drives' node IDs after one changed (the runner's bus filters)."""

    @property
    def slots(self) -> tuple[AxisSlot, ...]:
        """Every drive, in the scenario's order (unaddressed ones too)."""
        return tuple(self._slots)

    # --- who hears a frame ---------------------------------------------------------------------

    def reached(self, node_id: int | None, msg: Message) -> list[AxisSlot]:
        """The drives a CANSimple message to ``node_id`` reaches: the one with that node ID,
        every drive for a broadcast command (:data:`BROADCAST_TAKEN`) or Address request, none
        otherwise (another request to 0x3F is :meth:`unheard`)."""
        if node_id is None:
            return []
        if node_id == BROADCAST_NODE_ID:
            taken = type(msg) in BROADCAST_TAKEN or (
                isinstance(msg, RemoteRequest) and msg.cmd_id == ids.CMD_ADDRESS
            )
            return list(self._slots) if taken else []
        slot = self.by_node.get(node_id)
        return [] if slot is None else [slot]

    def take(self, slots: list[AxisSlot], msg: Message) -> tuple[bool, list[Frame]]:
        """``msg`` taken by these drives: (whether it is a host's frame, their replies)."""
        if isinstance(msg, RemoteRequest):
            return True, [f for slot in slots for f in self.answer(slot, msg)]
        if type(msg) not in COMMANDS:
            for slot in slots:
                self._ignore(slot.node_id, msg, DRIVE_ONLY)
            return False, []
        if isinstance(msg, Address):
            self._address(slots, msg)
            return True, []
        replies: list[Frame] = []
        for slot in slots:
            if isinstance(msg, RxSdo):
                node = slot.node_id  # a write of the node ID answers from the new one
                outcome = self.system.sdo(slot, msg)
                replies.extend(self.codec.encode(tx_sdo(slot, e, v)) for e, v in outcome.replies)
                reason = outcome.ignored
                if reason is not None:
                    self._ignore(node, msg, reason)
                continue
            node = slot.node_id
            if isinstance(msg, Reboot):
                reason = self.system.reboot_message(slot, msg)
            else:
                reason = apply_command(slot, msg)
            if reason is not None:
                self._ignore(node, msg, reason)
        return True, replies

    def command(self, slot: AxisSlot, msg: Message) -> bool:
        """Apply a host's command to ``slot``'s drive (an ignored one is recorded); False,
        recorded too, for a message that only drives send. Replies are dropped: use
        :meth:`take`."""
        return self.take([slot], msg)[0]

    def answer(self, slot: AxisSlot, msg: RemoteRequest) -> list[Frame]:
        """The drive's answer to a request, or none (recorded)."""
        if msg.cmd_id == ids.CMD_ADDRESS:  # sent unaddressed too (DBC CM_ BO_ 6)
            serial = slot.record.identity.serial_number
            return [self.codec.encode(Address(slot.node_id, slot.node_id, serial))]
        reply = telemetry_frame(self.codec, slot, msg.cmd_id)
        if reply is not None:
            return [reply]
        reason = UNANSWERED.get(msg.cmd_id, "not a message a drive sends on request")
        self._ignore(slot.node_id, msg, reason)
        return []

    def unheard(self, node_id: int | None, msg: Message) -> list[Frame]:
        """A message for a node without a drive here: no answer; a host's request to the
        broadcast node 0x3F (which every drive hears) other than Address is recorded, other
        nodes' traffic is not ours."""
        if node_id == BROADCAST_NODE_ID and isinstance(msg, RemoteRequest):
            self._ignore(node_id, msg, BROADCAST)
        return []

    # --- node IDs --------------------------------------------------------------------------

    def _address(self, slots: list[AxisSlot], msg: Address) -> None:
        """An Address frame: the drive of that serial number (0: every drive) takes the
        Node_ID; a drive with that Node_ID and another serial number goes unaddressed."""
        new = msg.address_node_id
        if not 0 <= new <= NODE_ID_UNADDRESSED:
            for slot in slots:
                self._ignore(slot.node_id, msg, f"refused: node ID {new} is not 0..63")
            return
        serial = msg.serial_number
        matching = [s for s in slots if serial in (0, s.record.identity.serial_number)]
        # drives stepping aside first, so that the one named can take the node ID
        for slot in slots:
            if slot not in matching and slot.node_id == new and new != NODE_ID_UNADDRESSED:
                self._move(slot, NODE_ID_UNADDRESSED, msg)
        for slot in matching:
            self._move(slot, new, msg)

    def _move(self, slot: AxisSlot, node_id: int, msg: Message) -> None:
        before = slot.record.can
        if node_id == before.node_id:
            return
        slot.record.can = replace(before, node_id=node_id)
        problem = self._renumber(slot, before)
        if problem is not None:
            slot.record.can = before
            self._ignore(before.node_id, msg, f"refused: {problem}")

    def _renumber(self, slot: AxisSlot, before: CanSettings) -> str | None:
        """``slot``'s CAN settings hold a new node ID (``before``: its old ones): move it
        in ``by_node``, or say why not (the ID is another drive's; then nothing changed)."""
        node = slot.node_id
        holder = self.by_node.get(node)
        if node != NODE_ID_UNADDRESSED and holder is not None and holder is not slot:
            return f"node {node} is another drive's"
        if self.by_node.get(before.node_id) is slot:
            del self.by_node[before.node_id]
        if node != NODE_ID_UNADDRESSED:
            self.by_node[node] = slot
        if self.on_nodes_changed is not None:
            self.on_nodes_changed(self.node_ids())
        return None

    def node_ids(self) -> tuple[int, ...]:
        """Every drive's node ID now, in the scenario's order (0x3F: unaddressed)."""
        return tuple(s.node_id for s in self._slots)

    # --- the record ----------------------------------------------------------------------

    def identify(self) -> dict[str, bool]:
        """Per drive (:func:`.slots.drive_keys`), whether its LED blinks to identify it."""
        slots = self._slots
        return {k: s.identify for k, s in zip(drive_keys(slots), slots, strict=True)}

    def entries(self) -> list[dict[str, object]]:
        """Every kind of ignored frame with its count, in order of first occurrence."""
        return [
            {"node": e.node_id, "message": e.message, "reason": e.reason, "count": n}
            for e, n in self.counts.items()
        ]

    def _ignore(self, node_id: int, msg: Message, reason: str) -> None:
        entry = Ignored(node_id, self.codec.name_of(msg), reason)
        seen = self.counts.get(entry, 0)
        self.counts[entry] = seen + 1
        if not seen and self.on_first is not None:
            self.on_first(entry.line())
