"""Saved configurations: what ODrive keeps in flash, kept in a directory across emulator runs.

ODrive's ``save_configuration`` stores the drive's configuration, which it loads at every
power-on; ``erase_configuration`` drops it (back to the defaults: here, the scenario's
values). The emulator keeps one JSON file per drive in a directory (``canarm-drive
--config-dir``), named by the drive's serial number: every configuration endpoint's value
in ODrive's units (:func:`drive_emulator.endpoints.config_values`), so it is a drive's
configuration as ODrive names it. Writes are atomic (a temporary file renamed over the old
one); a file that cannot be read as a saved configuration is a :class:`ConfigFileError`,
one line naming the file.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

from .endpoints import CanSettings, DriveRecord, EndpointError, config_values, stage_configuration
from .identity import drive_identity
from .scenario import UNADDRESSED_NODE_ID, DriveSpec, Scenario

__all__ = [
    "FORMAT",
    "ConfigFileError",
    "LoadedDrive",
    "config_path",
    "erase_configuration",
    "load_configuration",
    "load_saved_drives",
    "power_on",
    "save_configuration",
    "write_atomically",
]

FORMAT = "canarm-drive-configuration/1"


class ConfigFileError(Exception):
    """A saved configuration that cannot be used: ``"<file>: <why>"``."""


@dataclass(frozen=True, slots=True)
class LoadedDrive:
    """A scenario drive whose saved configuration was loaded: which, from where, and the CAN
    settings it holds (the node ID is in the scenario's drive already)."""

    index: int
    serial_number: int
    path: Path
    can: CanSettings

    def describe(self) -> str:
        """The emulator's line about it."""
        return (
            f"drive {self.index} (serial {self.serial_number:012X}): configuration loaded "
            f"from {self.path}, node {self.can.node_id}"
        )


def config_path(config_dir: Path, serial_number: int) -> Path:
    """The file of the drive with this serial number: 12 upper-case hex digits, ``.json``."""
    return config_dir / f"{serial_number:012X}.json"


def write_atomically(path: Path, text: str) -> None:
    """Write ``text`` to a fresh temporary file beside ``path`` and rename it over ``path``:
    a reader sees the old file or the new one, never a part. OSError if it cannot."""
    fd, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    except BaseException:
        try:
            os.unlink(temporary)
        except FileNotFoundError:
            pass
        raise


def save_configuration(config_dir: Path, drive: DriveRecord) -> Path:
    """ODrive's ``save_configuration``: the drive's configuration to its file (the directory
    is made if missing); the file's path. OSError if it cannot be written."""
    identity = drive.identity
    document = {
        "format": FORMAT,
        "serial_number": f"{identity.serial_number:012X}",
        "fw_version": identity.fw_text,
        "hw_version": identity.hw_text,
        "config": config_values(drive),
    }
    config_dir.mkdir(parents=True, exist_ok=True)
    path = config_path(config_dir, identity.serial_number)
    write_atomically(path, json.dumps(document, indent=4) + "\n")
    return path


def erase_configuration(config_dir: Path, serial_number: int) -> bool:
    """ODrive's ``erase_configuration``: the drive's file removed; False if it had none."""
    try:
        config_path(config_dir, serial_number).unlink()
    except FileNotFoundError:
        return False
    return True


def load_configuration(config_dir: Path, serial_number: int) -> dict[str, object] | None:
    """The saved configuration of the drive with this serial number (endpoint name -> value),
    or None if it has none. ConfigFileError for a file that is not one."""
    path = config_path(config_dir, serial_number)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigFileError(f"{path}: cannot read it ({exc})") from None
    try:
        document = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigFileError(
            f"{path}: not valid JSON ({exc.msg}, line {exc.lineno} column {exc.colno})"
        ) from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise ConfigFileError(f"{path}: not a saved drive configuration ('format': {FORMAT!r})")
    if document.get("serial_number") != f"{serial_number:012X}":
        raise ConfigFileError(
            f"{path}: holds serial number {document.get('serial_number')!r}, "
            f"not {serial_number:012X} as its name says"
        )
    config = document.get("config")
    if not isinstance(config, dict):
        raise ConfigFileError(f"{path}: 'config' must be a table of endpoint values")
    return config


def power_on(
    spec: DriveSpec, serial_number: int, config_dir: Path, can: CanSettings | None = None
) -> tuple[DriveSpec, CanSettings, Path | None]:
    """What a drive holds after a power-on or a reboot: the scenario's drive ``spec`` with its
    saved configuration (if it has one) loaded over it, node ID included; its CAN settings
    (``can``, default ODrive's, with the scenario's node ID, but for what the file saved);
    and the file it came from, or None. ``spec`` is the drive as the scenario gives it, so
    that a reboot after ``erase_configuration`` is back to the scenario's values.
    ConfigFileError for a bad file."""
    base = replace(can if can is not None else CanSettings(), node_id=spec.node_id)
    saved = load_configuration(config_dir, serial_number)
    if saved is None:
        return spec, base, None
    path = config_path(config_dir, serial_number)
    try:
        firmware, can = stage_configuration(spec.firmware, base, saved)
    except EndpointError as exc:
        raise ConfigFileError(f"{path}: {exc}") from None
    return replace(spec, firmware=firmware, node_id=can.node_id), can, path


def load_saved_drives(
    world: Scenario, config_dir: Path, can: CanSettings | None = None
) -> tuple[Scenario, tuple[LoadedDrive, ...]]:
    """The scenario with each drive's saved configuration (if it has one in ``config_dir``)
    loaded over its values, node ID included, as a drive loads its flash at power-on; and
    which drives had one (``can``: the CAN rates of a drive without a saved file, as in
    :func:`power_on`). ConfigFileError for a bad file, for two drives of one serial
    number and for saved node IDs that collide."""
    loaded: list[LoadedDrive] = []
    serials: dict[int, int] = {}
    drives = list(world.drives)
    for index in range(len(world.drives)):
        try:
            serial = drive_identity(world, index).serial_number
        except ValueError as exc:
            raise ConfigFileError(f"{config_dir}: {exc}") from None
        if serial in serials:
            raise ConfigFileError(
                f"{config_path(config_dir, serial)}: drives {serials[serial]} and {index} "
                "have the same serial number"
            )
        serials[serial] = index
        spec, settings, path = power_on(world.drives[index], serial, config_dir, can)
        if path is not None:
            drives[index] = spec
            loaded.append(LoadedDrive(index, serial, path, settings))
    world = replace(world, drives=tuple(drives))
    nodes = [d.node_id for d in world.drives]
    for drive in loaded:
        node = nodes[drive.index]
        if node != UNADDRESSED_NODE_ID and nodes.count(node) > 1:
            raise ConfigFileError(
                f"{drive.path}: node ID {nodes[drive.index]} is another drive's too"
            )
    return world, tuple(loaded)
