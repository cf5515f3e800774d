"""The robot's configuration: one TOML file read by the robot and the simulator alike.

Every section is a frozen dataclass with defaults fitted to the lineage's hardware, so an empty
(or missing) file is a working configuration. Loading checks every key and names the file, the
section and the key of each mistake; calibration tools update one section and write the file
atomically, leaving the rest as it was, comments included (``update``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomlkit
import tomlkit.exceptions

from mailbot.errors import MailbotError
from mailbot.ir import PROFILES
from mapping.commit import write_atomically

CONFIG_ENV = "MAILBOT_CONFIG"
#: A robot id: a topic level, a broker account and a client id, so plain ASCII, 1–64 characters.
ROBOT_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")


def robot_id_problem(value: object) -> str | None:
    """Why ``value`` cannot be a robot id, or None."""
    if isinstance(value, str) and ROBOT_ID.fullmatch(value):
        return None
    shown = value if not isinstance(value, str) or len(value) <= 70 else value[:67] + "..."
    return f"must be 1–64 letters, digits, '.', '_' or '-', starting with a letter or digit, not {shown!r}"


def give_way_rank(robot_id: str) -> int:
    """Where a robot stands in the order of giving way (``ClearanceConfig.give_way_s``): its id's
    trailing number less one ("mb-1" 0, "mb-2" 1), 0 without one. Robots of one fleet need ids
    with different numbers; two of one rank that meet head on both turn back."""
    digits = re.search(r"[0-9]+$", robot_id)
    return max(int(digits.group()) - 1, 0) if digits else 0


@dataclass(frozen=True, slots=True)
class RobotGeometry:
    """The Create 2's drive: shared by odometry, the simulator and the driver."""

    wheel_base_m: float = 0.235
    wheel_diameter_m: float = 0.072
    counts_per_rev: float = 508.8
    body_radius_m: float = 0.17
    max_wheel_mps: float = 0.5

    def __post_init__(self) -> None:
        for name in ("wheel_base_m", "wheel_diameter_m", "counts_per_rev", "body_radius_m", "max_wheel_mps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):  # odometry divides by most of these
                raise ValueError(f"{name}: must be a positive number, not {value!r}")
        if self.max_wheel_mps > 0.5:
            raise ValueError(
                f"max_wheel_mps: the Create 2 drives its wheels at 0.5 m/s at most, not {self.max_wheel_mps}"
            )

    @property
    def metres_per_count(self) -> float:
        return math.pi * self.wheel_diameter_m / self.counts_per_rev


@dataclass(frozen=True, slots=True)
class IrMount:
    """Where an IR sensor sits in the robot frame (x forward, y left, metres) and where it looks
    (degrees from straight ahead, counter-clockwise; -90 looks straight right)."""

    x_m: float
    y_m: float
    angle_deg: float


@dataclass(frozen=True, slots=True)
class IrConfig:
    """The sensors' model, where they sit, and each unit's own calibration if it has one.

    Sharp sensors differ unit to unit, so ``mailbot calibrate ir`` fits ``d_cm = a_cm · V^b`` to
    each sensor's measurements and stores it here (docs/ir-adc.md); the robot then converts that
    sensor's volts with its fit instead of the profile's. An ``a_cm`` of 0 means "not calibrated";
    a fit is both numbers or neither, so a hand edit cannot leave the robot with half of one.
    """

    #: ``gp2y0a41`` (4–30 cm), ``gp2y0a21`` (10–80 cm) or ``lineage`` (the 2021–23 robot as measured)
    profile: str = "gp2y0a41"
    #: The forward beam looks 20° ahead of the rear one, as in the 2022–23 code.
    front: IrMount = IrMount(0.06, -0.16, -70.0)
    rear: IrMount = IrMount(-0.02, -0.165, -90.0)
    front_fit_a_cm: float = 0.0
    front_fit_b: float = 0.0
    rear_fit_a_cm: float = 0.0
    rear_fit_b: float = 0.0

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f"profile: must be one of {', '.join(sorted(PROFILES))}, not {self.profile!r}")
        for sensor in ("front", "rear"):
            a_cm, b = getattr(self, f"{sensor}_fit_a_cm"), getattr(self, f"{sensor}_fit_b")
            if not (math.isfinite(a_cm) and a_cm >= 0):
                raise ValueError(f"{sensor}_fit_a_cm: must be a non-negative number (0: none), not {a_cm!r}")
            if a_cm > 0 and not (math.isfinite(b) and b < 0):
                raise ValueError(
                    f"{sensor}_fit_b: must be negative (the output falls with distance), not {b!r}"
                )
            if a_cm == 0 and b != 0:
                raise ValueError(f"{sensor}_fit_b: is set but {sensor}_fit_a_cm is 0; set both or neither")

    def sensor_fit(self, sensor: int) -> tuple[float, float] | None:
        """``(a_cm, b)`` for sensor 0 (front) or 1 (rear), indexed as ``IrSample.sensor`` is; None
        where that sensor has no fit of its own and the profile's conversion applies."""
        if sensor not in (0, 1):
            return None
        name = ("front", "rear")[sensor]
        a_cm, b = getattr(self, f"{name}_fit_a_cm"), getattr(self, f"{name}_fit_b")
        return (float(a_cm), float(b)) if a_cm > 0 else None


@dataclass(frozen=True, slots=True)
class BleConfig:
    """The beacons' radio as the robot hears it; docs/ble.md says where each number comes from
    (``python -m benchmarks.ble_fit`` refits the path loss from the lineage's files)."""

    rssi_at_1m_dbm: float = -69.5
    path_loss_exponent: float = 1.81
    packet_sigma_db: float = 5.2
    beacon_spread_sigma_db: float = 2.69
    # Decode probabilities well above the floor, solved so that 1–14.2 m averages the field's
    # 90.4 % / 84.8 % received (mailbot.sim.radio.field_reception; docs/ble.md).
    reception: float = 0.924
    reception_with_people: float = 0.906  # a person in the line of sight
    people_loss_db: float = 3.0  # an assumption: not measured
    sensitivity_dbm: float = -98.0
    advertising_interval_s: float = 0.1
    scan_interval_s: float = 0.01125  # BlueZ discovery: window = interval, always listening
    scan_window_s: float = 0.01125
    #: Per-beacon RSSI at 1 m, by beacon id, where a beacon has been calibrated on its own.
    rssi_at_1m_by_beacon: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Numbers the radio model cannot run with are refused here, where the file is read and
        before ``calibrate rssi --write-config`` writes one (a rising fit's negative exponent)."""
        rules = {
            "path_loss_exponent": (self.path_loss_exponent >= 0, "must be at least 0"),
            "packet_sigma_db": (self.packet_sigma_db >= 0, "must be at least 0"),
            "beacon_spread_sigma_db": (self.beacon_spread_sigma_db >= 0, "must be at least 0"),
            "reception": (0 <= self.reception <= 1, "must be between 0 and 1"),
            "reception_with_people": (0 <= self.reception_with_people <= 1, "must be between 0 and 1"),
            "people_loss_db": (self.people_loss_db >= 0, "must be at least 0"),
            "advertising_interval_s": (self.advertising_interval_s > 0, "must be positive"),
            "scan_interval_s": (self.scan_interval_s > 0, "must be positive"),
            "scan_window_s": (
                0 < self.scan_window_s <= self.scan_interval_s,
                f"must be positive and at most scan_interval_s ({self.scan_interval_s})",
            ),
        }
        for key in ("rssi_at_1m_dbm", "sensitivity_dbm", *rules):
            value = getattr(self, key)
            if not math.isfinite(value):
                raise ValueError(f"{key}: must be a finite number, not {value!r}")
        for key, (ok, rule) in rules.items():
            if not ok:
                raise ValueError(f"{key}: {rule}, not {getattr(self, key)!r}")
        for beacon_id, value in self.rssi_at_1m_by_beacon.items():
            if not math.isfinite(value):
                raise ValueError(f"rssi_at_1m_by_beacon: {beacon_id}: must be a finite number, not {value!r}")


@dataclass(frozen=True, slots=True)
class WallFollowConfig:
    """The wall-follow law's setpoint and gains (``trees.motion.wall_follow``); the defaults
    are the hand-set ones, ``mailbot tune --write-config`` stores tuned ones (docs/tuning.md)."""

    setpoint_m: float = 0.15
    c_e: float = 6.0  # 1/m²
    c_a: float = 4.9  # 1/m
    max_curvature: float = 4.0  # 1/m

    def __post_init__(self) -> None:
        for name in ("setpoint_m", "c_e", "c_a", "max_curvature"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be a positive number, not {value!r}")


@dataclass(frozen=True, slots=True)
class ClearanceConfig:
    """How the robot keeps clear of people and things ahead (``trees.clearance``, docs/autonomy.md).

    Speed is held to what can stop, braking at ``brake_mps2`` after ``latency_s``, with
    ``stop_gap_m`` left between the bumper and the nearest return on the path the robot is
    driving; a return beside that path (within ``beside_m`` of the swept body) holds it to
    ``passing_speed_mps``, rising to cruise with the gap. Stopped by a return for ``song_after_s``
    it plays "excuse me"; after ``replan_after_s`` it turns back and goes round where the map
    has another way.
    """

    brake_mps2: float = 0.8  # below the simulated Create's 1 m/s², so a stop is always in hand
    stop_gap_m: float = 0.14  # 0.3 m from the centre to what it stopped for, seen 12° off the axis
    latency_s: float = 0.045  # three 15 ms ticks: the signal read, the command, the wheels
    side_margin_m: float = 0.05
    beside_m: float = 0.2
    passing_speed_mps: float = 0.2
    song_after_s: float = 2.0
    replan_after_s: float = 10.0
    #: More than a turn back (about 4 s) and the drive out of the other's stopping distance.
    give_way_s: float = 5.0

    def __post_init__(self) -> None:
        for item in dataclasses.fields(self):  # every one a float
            value = getattr(self, item.name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{item.name}: must be a number, 0 or more, not {value!r}")
        if self.brake_mps2 <= 0:
            raise ValueError(f"brake_mps2: must be more than 0, not {self.brake_mps2!r}")


@dataclass(frozen=True, slots=True)
class LoopConfig:
    """The one loop's rates (``mailbot.runner``): sensors, perception, the localiser and the
    safety filter every 15 ms frame; the tree every ``tree_every``-th frame, its command held
    between. The robot and the simulator run the same (docs/simulator.md, "The whole stack's
    speed"). A held command is older, so the clearance rule's ``latency_s`` grows by the frames
    it is held (``mailbot.stack.tree_context``). Every third frame (22 Hz) by default since
    2026-12-24: the benches of docs/autonomy.md's "Measured" were run again with it."""

    tree_every: int = 3

    def __post_init__(self) -> None:
        if not 1 <= self.tree_every <= MAX_TREE_EVERY:
            raise ValueError(f"tree_every: must be 1 to {MAX_TREE_EVERY} frames, not {self.tree_every!r}")


#: The tree at least every 150 ms: the IR sensors read every 38 ms, the light bumper every frame.
MAX_TREE_EVERY = 10


@dataclass(frozen=True, slots=True)
class ServiceConfig:
    """``mailbot run``: which robot this is, where it keeps its jobs, its broker and its devices
    (docs/service.md)."""

    #: The ``<robot>`` of the MQTT topics and the client id (``mailbot-<robot>``): unique per robot.
    robot_id: str = "robot-1"
    #: A map directory, a junction CSV or a bundled map's name.
    map: str = "carleton"
    #: The SQLite job file; empty means ``$STATE_DIRECTORY`` (systemd), else the user's state dir.
    jobs_db: str = ""
    #: The Create 2's serial device (a udev name survives the cable being replugged).
    serial_port: str = "/dev/ttyUSB0"
    i2c_bus: int = 1
    #: The station the robot waits at (and docks at) between jobs; empty means where it starts.
    home: str = ""
    max_speed_mps: float = 0.4
    telemetry_hz: float = 4.0
    #: At a stop of a dispatcher's order (a ``waitForTrigger``), how long the person loading or
    #: collecting the mail has before the robot drives on (assumed: a letter or two into a box).
    station_dwell_s: float = 20.0
    #: This robot is one of a fleet: other robots may stand on the docks it passes, and it passes
    #: them clear (``trees.context.TreeContext.fleet``; docs/fleet.md, "Passing a docked robot").
    fleet: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.station_dwell_s) and 0 <= self.station_dwell_s <= 3600):
            raise ValueError(f"station_dwell_s: must be from 0 to 3600 seconds, not {self.station_dwell_s}")
        problem = robot_id_problem(self.robot_id)
        if problem:
            raise ValueError(f"robot_id: {problem}")
        if not (math.isfinite(self.max_speed_mps) and 0 < self.max_speed_mps <= 0.5):
            raise ValueError(f"max_speed_mps: must be above 0 and at most 0.5, not {self.max_speed_mps}")
        if not (math.isfinite(self.telemetry_hz) and 0 < self.telemetry_hz <= 66):
            raise ValueError(f"telemetry_hz: must be above 0 and at most 66, not {self.telemetry_hz}")


@dataclass(frozen=True, slots=True)
class BrokerConfig:
    """How to reach the MQTT broker and who to be there (docs/mqtt.md, "Security").

    Paths are read when the link starts, so a secret never sits in this world-readable file."""

    host: str = "localhost"
    #: 1883 is MQTT's port, 8883 MQTT over TLS.
    port: int = 1883
    #: The broker account; empty means the robot id (``mailbot run``) or the operator's login
    #: name (``mailbot dash``). Sent only with a password.
    username: str = ""
    #: A file holding the password on its first line, readable by its owner (and group) only.
    #: Empty: connect without credentials (a development broker).
    password_file: str = ""
    #: The CA certificate(s) the broker's certificate must chain to; set means TLS. Empty: plain TCP.
    ca_file: str = ""
    #: A client certificate and its private key, for a broker that asks for one (needs ca_file).
    cert_file: str = ""
    key_file: str = ""

    def __post_init__(self) -> None:
        if not self.host or any(c.isspace() for c in self.host):
            raise ValueError(f"host: must be a host name or address, not {self.host!r}")
        if not 0 < self.port < 65536:
            raise ValueError(f"port: must be 1–65535, not {self.port}")
        if self.username and not self.password_file:
            raise ValueError("username: needs password_file (a user name alone authenticates nothing)")
        if self.cert_file and not self.ca_file:
            raise ValueError("cert_file: needs ca_file (a client certificate is sent only over TLS)")
        if bool(self.cert_file) != bool(self.key_file):
            raise ValueError("cert_file and key_file: give both or neither")


@dataclass(frozen=True, slots=True)
class Config:
    robot: RobotGeometry = RobotGeometry()
    ir: IrConfig = IrConfig()
    ble: BleConfig = BleConfig()
    wall_follow: WallFollowConfig = WallFollowConfig()
    clearance: ClearanceConfig = ClearanceConfig()
    loop: LoopConfig = LoopConfig()
    service: ServiceConfig = ServiceConfig()
    broker: BrokerConfig = BrokerConfig()


def default_path() -> Path:
    """``$MAILBOT_CONFIG``, else ``/etc/mailbot/mailbot.toml`` if it exists, else the user's config."""
    if os.environ.get(CONFIG_ENV):
        return Path(os.environ[CONFIG_ENV])
    system = Path("/etc/mailbot/mailbot.toml")
    if system.is_file():
        return system
    base = Path(os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config")
    return base / "mailbot" / "mailbot.toml"


def load(path: Path | None = None) -> Config:
    """The configuration in ``path`` (or the default file); defaults where the file is silent."""
    path = path or default_path()
    if not path.exists():
        return Config()
    return parse(_read_text(path), str(path))


def parse(text: str, source: str = "config") -> Config:
    """The configuration a TOML text gives; ``source`` (the file) names every problem."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MailbotError(f"{source}: invalid TOML: {exc}") from None
    except RecursionError:  # tomllib recurses into nested arrays and inline tables
        raise MailbotError(f"{source}: invalid TOML: nested too deeply") from None
    return from_dict(data, source)


#: Keys that moved, with where they live now: an old file gets told, not "unknown key".
_MOVED = {("service", "broker_host"): "[broker] host", ("service", "broker_port"): "[broker] port"}


def from_dict(data: dict[str, Any], source: str = "config") -> Config:
    problems: list[str] = []
    config = _build(Config, data, source, "", problems)
    if problems:
        raise MailbotError(problems)
    return typing.cast(Config, config)


def _build(cls: type, data: Any, source: str, section: str, problems: list[str]) -> Any:
    where = f"[{section}]" if section else "top level"
    if not isinstance(data, dict):
        problems.append(f"{source}: {where}: expected a table, not {data!r}")
        return None  # the caller raises with every problem (IrMount has no defaults to build)
    known_problems = len(problems)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    for key, value in data.items():
        if key not in fields:
            moved = _MOVED.get((section, key))
            if moved:
                problems.append(f"{source}: {where} {key}: moved to {moved}")
                continue
            problems.append(f"{source}: {where}: unknown key {key!r} (known: {', '.join(fields)})")
            continue
        name = f"{section}.{key}" if section else key
        kind = hints[key]
        if dataclasses.is_dataclass(kind):
            default = fields[key].default
            merged = value
            if (
                isinstance(value, dict)
                and dataclasses.is_dataclass(default)
                and not isinstance(default, type)
            ):
                merged = {**dataclasses.asdict(default), **value}  # a partial table keeps the other defaults
            values[key] = _build(kind, merged, source, name, problems)  # type: ignore[arg-type]
        else:
            checked = _check(kind, value)
            if checked is None:
                problems.append(f"{source}: [{section}] {key}: expected {_describe(kind)}, not {value!r}")
            else:
                values[key] = checked
    if len(problems) > known_problems:
        return None  # the caller raises with every problem; a half-built table is never used
    try:
        return cls(**values)
    except TypeError as exc:  # a required field missing in a nested table
        problems.append(f"{source}: {where}: {exc}")
        return None
    except ValueError as exc:  # a value of the right type out of its range ("KEY: why")
        problems.append(f"{source}: {where} {exc}")
        return None


def _check(kind: Any, value: Any) -> Any:
    if kind is float:
        return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None
    if kind is int:
        return value if isinstance(value, int) and not isinstance(value, bool) else None
    if kind is str:
        return value if isinstance(value, str) else None
    if kind is bool:
        return value if isinstance(value, bool) else None
    if typing.get_origin(kind) is dict:
        _, item = typing.get_args(kind)
        if not isinstance(value, dict):
            return None
        items = {k: _check(item, v) for k, v in value.items()}
        return None if any(v is None for v in items.values()) else items
    if isinstance(kind, types.UnionType):
        return next((c for c in (_check(k, value) for k in typing.get_args(kind)) if c is not None), None)
    return None


def _describe(kind: Any) -> str:
    names = {float: "a number", int: "an integer", str: "a string", bool: "true or false"}
    if typing.get_origin(kind) is dict:
        return f"a table of {_describe(typing.get_args(kind)[1])}s"
    return names.get(kind, str(kind))


def update(path: Path, section: str, values: dict[str, Any]) -> Config:
    """Set keys of one section in the file (creating it), validate, and write atomically.

    The file keeps what a person wrote: its comments, the order of its tables and keys, its mode
    and owner (the service user must still read it), and a symlink stays a symlink (its target is
    rewritten). Nothing is written that ``load`` would refuse: the new file is checked first.
    """
    text = _read_text(path) if path.exists() else ""
    try:
        document = tomlkit.parse(text)
    except tomlkit.exceptions.TOMLKitError as exc:
        raise MailbotError(f"{path}: invalid TOML: {exc}") from None
    table = document.get(section)
    if table is None:
        table = tomlkit.table()
        document.add(section, table)
    elif not isinstance(table, dict):
        raise MailbotError(f"{path}: [{section}] is not a table; not changing it")
    for key, value in values.items():
        table[key] = value
    written = tomlkit.dumps(document)
    written = written if written.endswith("\n") else written + "\n"
    # What is checked is what will be read: the text written, parsed as `load` parses it.
    config = parse(written, str(path))
    if not path.parent.exists():
        try:
            path.parent.mkdir(parents=True)
        except OSError as exc:
            raise MailbotError(f"{path}: cannot create {path.parent}: {exc.strerror}") from None
    # One rename of a fsynced sibling; a symlink's target is the file replaced, its mode and
    # owner kept (a new file gets the umask's 0644: the service user must read it).
    write_atomically({path: written.encode()})
    return config


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise MailbotError(f"{path}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise MailbotError(f"{path}: not UTF-8 text") from None
