"""The Dynamixel control tables the gripper driver uses, read from ``config/gripper/servo_models.yaml``.

Register addresses, sizes, signedness and the role each register plays on a model are data, so supporting
another Protocol 2.0 servo is an entry in that file, not code. This module also holds the two byte-level
facts the driver needs about values on the wire: the SDK hands back every read as an unsigned integer (we
convert signed registers ourselves), and the Python SDK does not byte-stuff what it sends, so a value whose
packet would contain ``FF FF FD`` must never be sent (:func:`needs_stuffing`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from arrc_bt.config.loader import ConfigError, load_dataclass

#: The file beside ``gripper_config.yaml`` that holds the tables.
MODELS_FILE = "servo_models.yaml"
#: The roles every model must fill (see the file's header).
ROLES = ("goal_effort", "present_effort", "effort_limit")
#: Registers the driver reads or writes on every model.
REQUIRED = ("model_number", "firmware_version", "operating_mode", "max_position_limit", "min_position_limit",
            "torque_enable", "hardware_error_status", "profile_velocity", "goal_position", "moving",
            "present_position")
#: Addresses below this are EEPROM (writable only with torque off).
EEPROM_END = 64
INST_WRITE = 0x03


@dataclass(frozen=True)
class ServoModel:
    """One servo model: its model number, position range, velocity unit, gripping mode and registers.

    ``registers`` maps a name to ``(address, size, signed)``; ``roles`` maps a role to a register name.
    """

    model_number: int
    position_range: tuple[int, int]
    pulses_per_rev: int
    velocity_unit_rpm: float
    gripping_mode: int
    effort_max: int
    registers: Mapping[str, tuple[int, int, bool]]
    roles: Mapping[str, str]

    def check(self) -> list[tuple[str, str]]:
        problems = [(f"registers.{n}", "missing (the driver needs it)") for n in REQUIRED if n not in self.registers]
        for name, (address, size, _signed) in self.registers.items():
            if size not in (1, 2, 4) or not 0 <= address < 1024:
                problems.append((f"registers.{name}", f"needs size 1, 2 or 4 and an address in 0..1023, "
                                                      f"got [{address}, {size}]"))
        for role in ROLES:
            if self.roles.get(role) not in self.registers:
                problems.append((f"roles.{role}", f"must name one of this model's registers, got "
                                                  f"{self.roles.get(role)!r}"))
        lo, hi = self.position_range
        if not lo < hi:
            problems.append(("position_range", f"needs min < max, got [{lo}, {hi}]"))
        return problems

    def register(self, name: str) -> tuple[int, int, bool]:
        """``(address, size, signed)`` of a register or of a role's register."""
        return self.registers[self.roles.get(name, name)]

    def has(self, name: str) -> bool:
        return self.roles.get(name, name) in self.registers


@dataclass(frozen=True)
class ServoModels:
    models: Mapping[str, ServoModel]
    hardware_error_bits: Mapping[str, str]

    def by_name(self, name: str, file: str | Path, key: str = "servo.model") -> ServoModel:
        """The model called ``name``; a :class:`ConfigError` on ``file``/``key`` listing the known ones if none."""
        if name not in self.models:
            raise ConfigError(file, [(key, f"unknown servo model {name!r} (known: {', '.join(self.models)})")])
        return self.models[name]

    def name_of(self, model_number: int) -> str:
        """The model name for a model number a ping returned, or ``model number N`` when unknown."""
        for name, m in self.models.items():
            if m.model_number == model_number:
                return name
        return f"model number {model_number}"

    def describe_error(self, status: int) -> str:
        """Hardware Error Status bits in words, e.g. ``overload (...)``."""
        bits = [self.hardware_error_bits.get(str(b), f"bit {b}") for b in range(8) if status >> b & 1]
        return ", ".join(bits) or "none"


def load_servo_models(path: str | Path) -> ServoModels:
    """Read the model tables (strictly: file and key named on any problem)."""
    return load_dataclass(ServoModels, path)


def to_signed(value: int, size: int) -> int:
    """A register value as the SDK returns it (unsigned) to the signed number the servo meant."""
    bits = 8 * size
    return value - (1 << bits) if value >= 1 << (bits - 1) else value


def to_unsigned(value: int, size: int) -> int:
    """A signed value as the bytes the servo expects; raises ValueError when it does not fit ``size`` bytes."""
    bits = 8 * size
    if not -(1 << (bits - 1)) <= value < (1 << bits):
        raise ValueError(f"{value} does not fit in {size} byte(s)")
    return value & ((1 << bits) - 1)


def write_payload(address: int, size: int, value: int) -> list[int]:
    """The instruction and parameters of a WRITE of ``value`` (unsigned) at ``address``, as the SDK sends them."""
    return [INST_WRITE, address & 0xFF, address >> 8] + [(value >> (8 * i)) & 0xFF for i in range(size)]


def needs_stuffing(payload: list[int]) -> bool:
    """Whether a packet's instruction and parameters contain ``FF FF FD``, which the protocol requires to be
    stuffed (and the Python SDK sends unstuffed, so a servo would take it for a new header)."""
    return any(payload[i:i + 3] == [0xFF, 0xFF, 0xFD] for i in range(len(payload) - 2))


def stuffing_free(address: int, size: int, value: int, signed: bool, tolerance: int = 0) -> int:
    """``value``, or the nearest value within ``tolerance`` whose WRITE packet needs no stuffing.

    Raises:
        ValueError: every value within ``tolerance`` would need stuffing (never for a tolerance >= 1: two
            neighbours cannot both end in ``FF FF FD``).
    """
    for delta in sorted(range(-tolerance, tolerance + 1), key=abs):
        candidate = value + delta
        raw = to_unsigned(candidate, size) if signed else candidate
        if not needs_stuffing(write_payload(address, size, raw)):
            return candidate
    raise ValueError(f"writing {value} at address {address} would need byte stuffing, which dynamixel-sdk does "
                     f"not do; no value within {tolerance} avoids it")
