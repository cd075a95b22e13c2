"""The XM430 control table (Protocol 2.0 firmware) and the servo models the rig may use.

From the ROBOTIS e-manual pages of the XM430-W350 / XM430-W210: address, size, area
(EEPROM items are locked while Torque Enable is 1), access and value range of every
item. Values are little-endian; signed items are two's complement.

Used by both sides: the driver takes its addresses and unit conversions from here, and
the emulator keeps its memory and checks every write against it.
"""
from __future__ import annotations

import dataclasses
import math

EEPROM, RAM = "EEPROM", "RAM"
R, RW = "R", "RW"

TICKS_PER_REV = 4096
VELOCITY_UNIT_RPM = 0.229            # Present Velocity / Profile Velocity / Velocity Limit
ACCELERATION_UNIT_RPM2 = 214.577     # Profile Acceleration, rev/min^2
RETURN_DELAY_UNIT_S = 2e-6           # Return Delay Time, 2 us per unit
VOLTAGE_UNIT_V = 0.1                 # Present Input Voltage
EXTENDED_POSITION_RANGE = 1_048_575  # Goal Position in extended position mode: +-256 rev

OPERATING_MODES = {0: "current", 1: "velocity", 3: "position", 4: "extended position",
                   5: "current-based position", 16: "PWM"}
EXTENDED_POSITION_MODE = 4
CURRENT_BASED_POSITION_MODE = 5
# the winch modes a driver config may name (both multi-turn: a winch winds several turns)
WINCH_MODES = {"current_based_position": CURRENT_BASED_POSITION_MODE, "extended_position": EXTENDED_POSITION_MODE}
BUS_WATCHDOG_UNIT_S = 0.020  # Bus Watchdog(98): one unit, s
BUS_WATCHDOG_ERROR = -1      # Bus Watchdog(98) reads this after it fired, until 0 is written

# Baud Rate(8) register values (X430 series).
BAUD_RATES = {0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000,
              6: 4_000_000, 7: 4_500_000}

# Hardware Error Status(70) / Shutdown(63) bits.
HARDWARE_ERROR_BITS = {
    0x01: "input voltage error",
    0x04: "overheating error",
    0x08: "motor encoder error",
    0x10: "electrical shock error",
    0x20: "overload error",
}

FAST_SYNC_READ_MIN_FIRMWARE = 45  # e-manual: X430/540 series, firmware v45 or above


def describe_hardware_error(bits: int) -> str:
    """Human-readable list of the set Hardware Error Status bits ('' when none)."""
    names = [name for bit, name in HARDWARE_ERROR_BITS.items() if bits & bit]
    unknown = bits & ~sum(HARDWARE_ERROR_BITS)
    if unknown:
        names.append(f"unknown bits 0x{unknown:02X}")
    return ", ".join(names)


@dataclasses.dataclass(frozen=True)
class Item:
    """One control-table item: ``size`` bytes at ``address``; ``low..high`` its valid range."""

    name: str
    address: int
    size: int
    area: str
    access: str
    initial: int
    low: int
    high: int
    signed: bool = False

    def encode(self, value: int) -> bytes:
        return int(value).to_bytes(self.size, "little", signed=self.signed)

    def decode(self, data: bytes) -> int:
        return int.from_bytes(bytes(data[:self.size]), "little", signed=self.signed)


@dataclasses.dataclass(frozen=True)
class ModelSpec:
    """A servo model: its Model Number and the figures the unit conversions need.

    Attributes:
        current_unit_a: Present Current / Current Limit unit, A (about 2.69 mA).
        torque_constant_nm_per_a: stall torque / stall current at 12 V, N m/A. A linear
            approximation of the performance graph: it ignores the no-load current,
            friction and the curve's bend, so efforts are good to perhaps +-20 %.
        no_load_speed_rpm: at 12 V, rev/min (the emulator's top speed).
        stall_current_a: at 12 V, A.
        initial: model-specific initial values (item name -> value).
    """

    name: str
    model_number: int
    current_unit_a: float
    torque_constant_nm_per_a: float
    no_load_speed_rpm: float
    stall_current_a: float
    initial: dict


MODELS = {
    "XM430-W350": ModelSpec("XM430-W350", 1020, 2.69e-3, 4.1 / 2.3, 46.0, 2.3,
                            {"Current Limit": 1193, "Velocity Limit": 350}),
    "XM430-W210": ModelSpec("XM430-W210", 1030, 2.69e-3, 3.0 / 2.3, 77.0, 2.3,
                            {"Current Limit": 1193, "Velocity Limit": 330}),
}


def model_spec(name: str) -> ModelSpec:
    try:
        return MODELS[name]
    except KeyError:
        raise ValueError(f"model: unknown servo model {name!r}; known models are {sorted(MODELS)}") from None


_I32 = (-2**31, 2**31 - 1)


def _items() -> list[Item]:
    items = [
        Item("Model Number", 0, 2, EEPROM, R, 1020, 0, 65535),
        Item("Model Information", 2, 4, EEPROM, R, 0, 0, 2**32 - 1),
        Item("Firmware Version", 6, 1, EEPROM, R, 48, 0, 255),
        Item("ID", 7, 1, EEPROM, RW, 1, 0, 252),
        Item("Baud Rate", 8, 1, EEPROM, RW, 1, 0, 7),
        Item("Return Delay Time", 9, 1, EEPROM, RW, 250, 0, 254),
        Item("Drive Mode", 10, 1, EEPROM, RW, 0, 0, 0x0D),
        Item("Operating Mode", 11, 1, EEPROM, RW, 3, 0, 16),
        Item("Secondary ID", 12, 1, EEPROM, RW, 255, 0, 255),
        Item("Protocol Type", 13, 1, EEPROM, RW, 2, 1, 2),
        Item("Homing Offset", 20, 4, EEPROM, RW, 0, -1_044_479, 1_044_479, True),
        Item("Moving Threshold", 24, 4, EEPROM, RW, 10, 0, 1023),
        Item("Temperature Limit", 31, 1, EEPROM, RW, 80, 0, 100),
        Item("Max Voltage Limit", 32, 2, EEPROM, RW, 160, 95, 160),
        Item("Min Voltage Limit", 34, 2, EEPROM, RW, 95, 95, 160),
        Item("PWM Limit", 36, 2, EEPROM, RW, 885, 0, 885),
        Item("Current Limit", 38, 2, EEPROM, RW, 1193, 0, 1193),
        Item("Acceleration Limit", 40, 4, EEPROM, RW, 32767, 0, 32767),
        Item("Velocity Limit", 44, 4, EEPROM, RW, 350, 0, 1023),
        Item("Max Position Limit", 48, 4, EEPROM, RW, 4095, 0, 4095),
        Item("Min Position Limit", 52, 4, EEPROM, RW, 0, 0, 4095),
        Item("Shutdown", 63, 1, EEPROM, RW, 52, 0, 0x3D),
        Item("Torque Enable", 64, 1, RAM, RW, 0, 0, 1),
        Item("LED", 65, 1, RAM, RW, 0, 0, 1),
        Item("Status Return Level", 68, 1, RAM, RW, 2, 0, 2),
        Item("Registered Instruction", 69, 1, RAM, R, 0, 0, 1),
        Item("Hardware Error Status", 70, 1, RAM, R, 0, 0, 255),
        Item("Velocity I Gain", 76, 2, RAM, RW, 1920, 0, 16383),
        Item("Velocity P Gain", 78, 2, RAM, RW, 100, 0, 16383),
        Item("Position D Gain", 80, 2, RAM, RW, 0, 0, 16383),
        Item("Position I Gain", 82, 2, RAM, RW, 0, 0, 16383),
        Item("Position P Gain", 84, 2, RAM, RW, 800, 0, 16383),
        Item("Feedforward 2nd Gain", 88, 2, RAM, RW, 0, 0, 16383),
        Item("Feedforward 1st Gain", 90, 2, RAM, RW, 0, 0, 16383),
        Item("Bus Watchdog", 98, 1, RAM, RW, 0, -1, 127, True),
        Item("Goal PWM", 100, 2, RAM, RW, 885, -885, 885, True),
        Item("Goal Current", 102, 2, RAM, RW, 1193, -1193, 1193, True),
        Item("Goal Velocity", 104, 4, RAM, RW, 0, -1023, 1023, True),
        Item("Profile Acceleration", 108, 4, RAM, RW, 0, 0, 32767),
        Item("Profile Velocity", 112, 4, RAM, RW, 0, 0, 32767),
        Item("Goal Position", 116, 4, RAM, RW, 0, -EXTENDED_POSITION_RANGE, EXTENDED_POSITION_RANGE, True),
        Item("Realtime Tick", 120, 2, RAM, R, 0, 0, 32767),
        Item("Moving", 122, 1, RAM, R, 0, 0, 1),
        Item("Moving Status", 123, 1, RAM, R, 0, 0, 255),
        Item("Present PWM", 124, 2, RAM, R, 0, -885, 885, True),
        Item("Present Current", 126, 2, RAM, R, 0, -32768, 32767, True),
        Item("Present Velocity", 128, 4, RAM, R, 0, *_I32, True),
        Item("Present Position", 132, 4, RAM, R, 0, *_I32, True),
        Item("Velocity Trajectory", 136, 4, RAM, R, 0, *_I32, True),
        Item("Position Trajectory", 140, 4, RAM, R, 0, *_I32, True),
        Item("Present Input Voltage", 144, 2, RAM, R, 120, 0, 65535),
        Item("Present Temperature", 146, 1, RAM, R, 30, 0, 255),
    ]
    # Indirect Address n points Indirect Data n at any item byte (initial: the data's own address).
    for n in range(56):
        addr = 168 + 2 * n if n < 28 else 578 + 2 * (n - 28)
        data = 224 + n if n < 28 else 634 + (n - 28)
        items.append(Item(f"Indirect Address {n + 1}", addr, 2, RAM, RW, data, 64, 661))
        items.append(Item(f"Indirect Data {n + 1}", data, 1, RAM, RW, 0, 0, 255))
    return sorted(items, key=lambda it: it.address)


ITEMS = tuple(_items())
BY_NAME = {it.name: it for it in ITEMS}
BY_ADDRESS = {it.address: it for it in ITEMS}
TABLE_SIZE = 662  # one past Indirect Data 56 (661)
# item that covers each byte address (None: reserved)
OWNER = [None] * TABLE_SIZE
for _it in ITEMS:
    for _a in range(_it.address, _it.address + _it.size):
        OWNER[_a] = _it
INDIRECT_DATA = {it.address: int(it.name.rsplit(" ", 1)[1]) for it in ITEMS if it.name.startswith("Indirect Data")}


def indirect_address_item(n: int) -> Item:
    return BY_NAME[f"Indirect Address {n}"]


def indirect_data_item(n: int) -> Item:
    return BY_NAME[f"Indirect Data {n}"]


def address(name: str) -> int:
    return BY_NAME[name].address


# Unit conversions ------------------------------------------------------------------------

def ticks_to_rad(ticks: float) -> float:
    """Encoder ticks -> shaft angle, rad (4096 ticks a revolution)."""
    return ticks * (2.0 * math.pi / TICKS_PER_REV)


def rad_to_ticks(angle: float) -> float:
    return angle * (TICKS_PER_REV / (2.0 * math.pi))


def velocity_units_to_rad_s(units: float) -> float:
    """Present Velocity units (0.229 rev/min) -> rad/s."""
    return units * VELOCITY_UNIT_RPM * 2.0 * math.pi / 60.0


def rad_s_to_velocity_units(rad_s: float) -> float:
    return rad_s * 60.0 / (2.0 * math.pi * VELOCITY_UNIT_RPM)


def velocity_units_to_ticks_s(units: float) -> float:
    return units * VELOCITY_UNIT_RPM / 60.0 * TICKS_PER_REV


def acceleration_units_to_ticks_s2(units: float) -> float:
    """Profile Acceleration units (214.577 rev/min^2) -> ticks/s^2."""
    return units * ACCELERATION_UNIT_RPM2 / 3600.0 * TICKS_PER_REV


def rad_s2_to_acceleration_units(rad_s2: float) -> float:
    return rad_s2 * 3600.0 / (2.0 * math.pi * ACCELERATION_UNIT_RPM2)
