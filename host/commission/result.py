"""What commissioning found, per joint, and what it does with a host config: pick the mapping
among the fitted hypotheses, check a config against it, write one that matches it.

The arm's mirror image (both directions flipped, ``q1 -> pi - q1``, ``q2 -> -q2``) needs the
same gravity torques, so the hold torques alone cannot tell the two apart. Of the hypotheses
that fit as well as the best, the one chosen puts the arm's present pose inside the nominal
config's joint limits, then disagrees with the nominal directions least, then lies nearest the
nominal offsets (at the joint). The zero offset is taken modulo a joint turn so that the
present pose lies in (-pi, pi].
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from host.commission.fit import Hypothesis
from host.config import HostConfig
from host.errors import CanarmError

__all__ = ["JointMapping", "Tolerances", "check_config", "choose", "render_host_config"]

_SAME_FIT = 1.02
"""Hypotheses within 2 % of the best residual fit as well (the mirror image fits exactly)."""


@dataclass(frozen=True, slots=True)
class JointMapping:
    node_id: int
    direction: int
    gear_ratio: float
    gear_sigma: float
    zero_offset_rad: float
    offset_sigma_rad: float
    start_q_rad: float
    """Where the joint stood, in this mapping."""


@dataclass(frozen=True, slots=True)
class Tolerances:
    gear_rel: float = 0.02
    """A nominal gear within 2 % (or 4 sigma) of the found one passes."""
    offset_joint_rad: float = 0.005
    """A nominal zero offset within this at the joint (times the gear at the motor), or 4
    sigma, passes."""


def _normalised(h: Hypothesis, start: tuple[float, float]) -> Hypothesis:
    offs = list(h.offset_rad)
    for j in range(2):
        q = (start[j] - offs[j]) / h.k[j]
        turns = round(q / (2 * math.pi))
        offs[j] += turns * 2 * math.pi * h.k[j]
    return Hypothesis(
        h.k, (offs[0], offs[1]), h.k_sigma, h.offset_sigma_rad, h.residual_rms_nm, h.friction_nm
    )


def choose(
    hypotheses: list[Hypothesis], nominal: HostConfig, start: tuple[float, float]
) -> tuple[list[JointMapping], str]:
    """The mapping chosen and one line saying how the others were ruled out."""
    if not hypotheses:
        raise CanarmError("commissioning: no mapping fits the measured torques")
    best = hypotheses[0].residual_rms_nm
    same = _SAME_FIT * best + 1e-9
    alike = [_normalised(h, start) for h in hypotheses if h.residual_rms_nm <= same]
    others = [h for h in hypotheses if h.residual_rms_nm > same]
    joints = nominal.joints

    def rank(h: Hypothesis) -> tuple[int, int, float]:
        q = h.q_at(start)
        outside = sum(not (jc.q_min_rad <= q[j] <= jc.q_max_rad) for j, jc in enumerate(joints))
        flips = sum((h.k[j] > 0) != (jc.direction > 0) for j, jc in enumerate(joints))
        dist = sum(
            abs(h.offset_rad[j] - jc.zero_offset_rad) / abs(h.k[j]) for j, jc in enumerate(joints)
        )
        return outside, flips, dist

    alike.sort(key=rank)
    h = alike[0]
    q = h.q_at(start)
    mapping = [
        JointMapping(
            node_id=jc.node_id,
            direction=1 if h.k[j] > 0 else -1,
            gear_ratio=abs(h.k[j]),
            gear_sigma=h.k_sigma[j],
            zero_offset_rad=h.offset_rad[j],
            offset_sigma_rad=h.offset_sigma_rad[j],
            start_q_rad=q[j],
        )
        for j, jc in enumerate(joints)
    ]
    why = []
    if len(alike) > 1:
        why.append(
            f"its mirror image (directions {_dirs(alike[1])}) fits as well; chosen by the "
            "nominal config's joint limits, directions and offsets"
        )
    if others:
        ratio = others[0].residual_rms_nm / best if best > 0 else math.inf
        why.append(f"the other directions fit {ratio:.2f}x worse")
    return mapping, "; ".join(why) or "one hypothesis fits"


def _dirs(h: Hypothesis) -> str:
    return ", ".join("+1" if k > 0 else "-1" for k in h.k)


def check_config(
    found: list[JointMapping], nominal: HostConfig, tol: Tolerances = Tolerances()
) -> list[str]:
    """One line per mismatch between the nominal config and what was found (none: it fits)."""
    out = []
    for j, (m, jc) in enumerate(zip(found, nominal.joints, strict=True)):
        name = f"joint {j + 1} (node {jc.node_id})"
        if jc.direction != m.direction:
            out.append(f"{name}: direction is {m.direction:+d}, the config says {jc.direction:+d}")
        gear_tol = max(tol.gear_rel * m.gear_ratio, 4 * m.gear_sigma)
        if abs(jc.gear_ratio - m.gear_ratio) > gear_tol:
            out.append(
                f"{name}: gear_ratio is {m.gear_ratio:.4g} +- {m.gear_sigma:.2g}, the config "
                f"says {jc.gear_ratio:g}"
            )
        off_tol = max(tol.offset_joint_rad * m.gear_ratio, 4 * m.offset_sigma_rad)
        if abs(jc.zero_offset_rad - m.zero_offset_rad) > off_tol:
            out.append(
                f"{name}: zero_offset_rad is {m.zero_offset_rad:.4f} +- "
                f"{m.offset_sigma_rad:.2g} (motor side), the config says {jc.zero_offset_rad:g}"
            )
    return out


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "inf" if v == math.inf else "-inf" if v == -math.inf else repr(v)
    if isinstance(v, int):
        return str(v)
    return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'


def render_host_config(
    found: list[JointMapping],
    nominal_path: Path | None,
    nominal: HostConfig,
    note: str,
    stamp: Mapping[str, Any] | None = None,
) -> str:
    """A host.toml with the found mapping, the nominal file's arm and every other key of its
    joints (limits) kept as they were, and ``stamp`` as its ``[commissioned]`` table
    (``load_host_config`` reads it back)."""
    raw: dict[str, Any] = {}
    if nominal_path is not None:
        raw = tomllib.loads(Path(nominal_path).read_text(encoding="utf-8"))
    lines = [f"# Written by canarm commission: {note}"]
    for key in ("arm_preset", "payload_kg"):
        if key in raw:
            lines.append(f"{key} = {_value(raw[key])}")
    arm = raw.get("arm", {})
    plain = {k: v for k, v in arm.items() if not isinstance(v, dict)}
    if plain:
        lines += ["", "[arm]", *(f"{k} = {_value(v)}" for k, v in plain.items())]
    for name, table in arm.items():
        if isinstance(table, dict):
            lines += ["", f"[arm.{name}]", *(f"{k} = {_value(v)}" for k, v in table.items())]
    tables = raw.get("joint", [])
    for j, (m, jc) in enumerate(zip(found, nominal.joints, strict=True)):
        kept = tables[j] if j < len(tables) else {}
        lines += [
            "",
            "[[joint]]",
            f"node_id = {m.node_id}",
            f"gear_ratio = {m.gear_ratio:.6g}       # +- {m.gear_sigma:.2g} (1 sigma)",
            f"direction = {m.direction}",
            f"zero_offset_rad = {m.zero_offset_rad:.6g}  # +- {m.offset_sigma_rad:.2g} motor side",
        ]
        for key, v in kept.items():
            if key not in ("node_id", "gear_ratio", "direction", "zero_offset_rad"):
                lines.append(f"{key} = {_value(v)}")
        del jc
    if stamp:
        lines += ["", "[commissioned]", *(f"{k} = {_value(v)}" for k, v in stamp.items())]
    return "\n".join(lines) + "\n"
