"""The run's per-cycle channels: topics, JSON schemas and messages, one definition for the
run log (``run.mcap``) and the live view, so Foxglove and PlotJuggler see the same topics in
a file and live.

Every message is a flat JSON object (one number per field: both tools plot a field without
plugins), with ``t`` the simulated time of its control cycle in seconds; a field's unit is
in its schema's description. A value not known (the true state of a lockstep run before the
emulator's record is merged, a joint never measured) is ``null``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from host.run.loop import RunRecord

__all__ = [
    "CYCLE_TOPICS",
    "TOPIC_DRIVES",
    "TOPIC_ERROR",
    "TOPIC_REFERENCE",
    "TOPIC_STATE",
    "TOPIC_TORQUE",
    "controller_message",
    "controller_schema",
    "controller_topic",
    "cycle_messages",
    "drives_message",
    "drives_schema",
    "json_number",
    "object_schema",
    "schema",
]

TOPIC_STATE = "/arm/state"
TOPIC_REFERENCE = "/arm/reference"
TOPIC_TORQUE = "/arm/torque"
TOPIC_ERROR = "/arm/error"
TOPIC_DRIVES = "/drives/state"

_FIELDS: dict[str, tuple[tuple[str, str], ...]] = {
    TOPIC_STATE: (
        ("q1", "rad, true joint 1 angle (the simulation's)"),
        ("q2", "rad, true joint 2 angle"),
        ("dq1", "rad/s, true joint 1 velocity"),
        ("dq2", "rad/s, true joint 2 velocity"),
        ("q1_meas", "rad, joint 1 angle from its encoder estimate (what the controller saw)"),
        ("q2_meas", "rad, joint 2 angle from its encoder estimate"),
        ("dq1_meas", "rad/s, joint 1 velocity from its encoder estimate"),
        ("dq2_meas", "rad/s, joint 2 velocity from its encoder estimate"),
        ("held1", "cycles joint 1 has run on held (extrapolated) feedback; 0: fresh"),
        ("held2", "cycles joint 2 has run on held (extrapolated) feedback; 0: fresh"),
    ),
    TOPIC_REFERENCE: (
        ("q1", "rad, joint 1 reference angle"),
        ("q2", "rad, joint 2 reference angle"),
        ("dq1", "rad/s, joint 1 reference velocity"),
        ("dq2", "rad/s, joint 2 reference velocity"),
    ),
    TOPIC_TORQUE: (
        (
            "tau1",
            "N m, joint 1 torque sent (after the host's limit; the feed-forward for a "
            "position or velocity controller)",
        ),
        ("tau2", "N m, joint 2 torque sent"),
    ),  # fmt: skip
    TOPIC_ERROR: (
        ("e1", "rad, joint 1 tracking error q - q_ref (true state)"),
        ("e2", "rad, joint 2 tracking error q - q_ref (true state)"),
        ("e1_meas", "rad, joint 1 error as measured, q_meas - q_ref"),
        ("e2_meas", "rad, joint 2 error as measured, q_meas - q_ref"),
    ),
}
CYCLE_TOPICS = tuple(_FIELDS)
"""The topics every control cycle has a message on (the drives' and the controller's aside)."""

_T_FIELD = ("t", "s, simulated time of the control cycle")


def object_schema(title: str, fields: Sequence[tuple[str, str]]) -> dict[str, Any]:
    """A JSON schema of a flat object whose fields are numbers (or null), each described."""
    props = {name: {"type": ["number", "null"], "description": doc} for name, doc in fields}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": props,
        "required": [name for name, _ in fields],
    }


def schema(topic: str) -> dict[str, Any]:
    """The JSON schema of one of :data:`CYCLE_TOPICS`."""
    return object_schema(f"canarm{topic.replace('/', '.')}", (_T_FIELD, *_FIELDS[topic]))


def json_number(value: float) -> float | None:
    """A float as JSON holds it: NaN and infinities as null."""
    v = float(value)
    return v if math.isfinite(v) else None


def cycle_messages(rec: RunRecord, k: int) -> dict[str, dict[str, float | None]]:
    """Row ``k`` of ``rec`` as one message per topic of :data:`CYCLE_TOPICS`."""
    n = json_number
    t = float(rec.t[k])
    q, dq, qm, dqm, qr = rec.q[k], rec.dq[k], rec.q_meas[k], rec.dq_meas[k], rec.q_ref[k]
    dqr, tau, held = rec.dq_ref[k], rec.tau[k], rec.held[k]
    return {
        TOPIC_STATE: {
            "t": t, "q1": n(q[0]), "q2": n(q[1]), "dq1": n(dq[0]), "dq2": n(dq[1]),
            "q1_meas": n(qm[0]), "q2_meas": n(qm[1]), "dq1_meas": n(dqm[0]),
            "dq2_meas": n(dqm[1]), "held1": int(held[0]), "held2": int(held[1]),
        },
        TOPIC_REFERENCE: {
            "t": t, "q1": n(qr[0]), "q2": n(qr[1]), "dq1": n(dqr[0]), "dq2": n(dqr[1]),
        },
        TOPIC_TORQUE: {"t": t, "tau1": n(tau[0]), "tau2": n(tau[1])},
        TOPIC_ERROR: {
            "t": t, "e1": n(q[0] - qr[0]), "e2": n(q[1] - qr[1]),
            "e1_meas": n(qm[0] - qr[0]), "e2_meas": n(qm[1] - qr[1]),
        },
    }  # fmt: skip


def drives_schema(node_ids: Sequence[int]) -> dict[str, Any]:
    """The schema of :data:`TOPIC_DRIVES`: per node, its axis state as last heard."""
    fields = [_T_FIELD]
    for node in node_ids:
        fields.append((f"state{node}", f"node {node}'s Axis_State (ODrive AxisState number)"))
    out = object_schema("canarm.drives.state", fields)
    for node in node_ids:
        out["properties"][f"state{node}_name"] = {
            "type": ["string", "null"],
            "description": f"node {node}'s Axis_State by name (IDLE, CLOSED_LOOP_CONTROL, ...)",
        }
    return out


def drives_message(t: float, states: Mapping[int, Any]) -> dict[str, Any]:
    """A :data:`TOPIC_DRIVES` message from ``{node: AxisState or None}`` (None: not heard)."""
    out: dict[str, Any] = {"t": float(t)}
    for node, state in states.items():
        out[f"state{node}"] = None if state is None else int(state)
        out[f"state{node}_name"] = None if state is None else getattr(state, "name", str(state))
    return out


def controller_topic(name: str) -> str:
    """The topic of a controller's own signals (its ``diagnostics()``)."""
    return f"/controller/{name}"


def controller_schema(name: str, shapes: Mapping[str, tuple[int, ...]]) -> dict[str, Any]:
    """The schema of a controller's diagnostics: a scalar signal is one field; an array's
    elements are ``NAME_1``, ``NAME_2``, ... (joint-wise), or ``NAME_j_r`` for a 2-D one."""
    fields = [_T_FIELD] + [(f, f"{name} diagnostic {f}") for f in _flat_names(shapes)]
    return object_schema(f"canarm.controller.{name}", fields)


def controller_message(
    t: float, values: Mapping[str, np.ndarray], k: int
) -> dict[str, float | None]:
    """Row ``k`` of a controller's recorded diagnostics (``RunRecord.diagnostics``)."""
    out: dict[str, float | None] = {"t": float(t)}
    for key, arr in values.items():
        row = np.asarray(arr[k], dtype=float)
        if row.ndim == 0:
            out[key] = json_number(float(row))
        else:
            for index in np.ndindex(row.shape):
                out[key + "_" + "_".join(str(i + 1) for i in index)] = json_number(
                    float(row[index])
                )
    return out


def _flat_names(shapes: Mapping[str, tuple[int, ...]]) -> list[str]:
    names = []
    for key, shape in shapes.items():
        if not shape:
            names.append(key)
        else:
            names += [key + "_" + "_".join(str(i + 1) for i in ix) for ix in np.ndindex(shape)]
    return names
