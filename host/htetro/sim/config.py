"""The plant configuration: one TOML file (``htetro/data/plant.toml``) with every number of the twin."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

DEFAULT_PLANT_FILE = Path(__file__).resolve().parent.parent / "data" / "plant.toml"
# Sample plants shipped with the package (data/plants/NAME.toml): --plant NAME takes one.
SAMPLE_PLANTS_DIR = DEFAULT_PLANT_FILE.parent / "plants"


def sample_plants() -> list[str]:
    """The names of the packaged sample plants."""
    return sorted(p.stem for p in SAMPLE_PLANTS_DIR.glob("*.toml"))


def plant_file(spec: str | Path) -> Path:
    """A plant file's path: ``spec`` itself, or the sample plant of that name when no such file exists."""
    path = Path(spec)
    sample = SAMPLE_PLANTS_DIR / f"{spec}.toml"
    return sample if not path.exists() and sample.is_file() else path


class ConfigError(ValueError):
    """A plant file that cannot be used; the message names the key and why."""


@dataclass(frozen=True)
class PlantConfig:
    seed: int = 1
    block_size_m: float = 0.25
    hinge_sides: tuple[int, int, int] = (-1, 1, 1)
    wheel_radius_m: float = 0.028
    wheel_dist_m: float = 0.095
    theta_min_deg: float = 0.0
    theta_max_deg: float = 180.0
    wheel_counts_per_rev: int = 8256
    motor_top_speed_rad_s: float = 5.86
    motor_time_constant_s: float = 0.05
    motor_accel_limit_rad_s2: float = 30.0
    motor_gain_error_std: float = 0.015
    wheel_speed_noise_std: float = 0.05
    wheel_slip_std: float = 0.02
    wheel_map: tuple[tuple[int, ...], ...] = (
        (1, 2, 11, 12), (21, 22, 31, 32), (41, 42, 51, 52), (61, 62, 71, 72))
    hinge_friction: float = 0.001
    hinge_limit_margin_deg: float = 0.0
    plant_step_s: float = 0.02
    roboclaw_baud: int = 115200
    roboclaw_first_address: int = 0x80
    roboclaw_count: int = 8
    roboclaw_reply_latency_s: float = 0.0005
    roboclaw_gap_discard_s: float = 0.010
    roboclaw_version: str = "USB Roboclaw 2x7a v4.1.34"
    roboclaw_battery_v: float = 7.4
    battery_drain_v_per_s: float = 0.0
    rc_error_address: int = 0
    rc_error_bits: int = 0
    rc_error_at_s: float = 0.0
    wheel_stall: str = ""
    wheel_stall_at_s: float = 0.0
    motor_free_current_a: float = 0.3
    motor_stall_current_a: float = 6.0
    roboclaw_ambient_c: float = 25.0
    roboclaw_heat_c_per_a2: float = 0.5
    roboclaw_thermal_tau_s: float = 30.0
    roboclaw_ispeed_step_qpps: float = 0.0
    encoder_baud: int = 38400
    encoder_addresses: tuple[int, int, int] = (1, 2, 3)
    encoder_register: int = 0
    encoder_counts_per_rev: int = 360
    hinge_encoder_resolution_deg: float = 1.0
    encoder_zero_counts: tuple[int, int, int] = (0, 0, 0)
    encoder_direction: tuple[int, int, int] = (1, 1, 1)
    encoder_reply_latency_s: float = 0.001
    pose_sensor_rate_hz: float = 0.0
    pose_sensor_noise_m: float = 0.01
    pose_sensor_noise_deg: float = 1.0
    pose_sensor_latency_s: float = 0.1
    start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_theta_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    source: str = field(default="<defaults>", compare=False)

    @property
    def motor_top_speed_qpps(self) -> float:
        return self.motor_top_speed_rad_s * self.wheel_counts_per_rev / (2.0 * math.pi)

    def replace(self, **changes: Any) -> PlantConfig:
        return dataclasses.replace(self, **changes)


# (min, max) of every number; tuples are checked element by element.
_RANGES: dict[str, tuple[float, float]] = {
    "seed": (0, 2**63 - 1),
    "block_size_m": (0.05, 1.0),
    "wheel_radius_m": (0.005, 0.2),
    "wheel_dist_m": (0.01, 0.5),
    "theta_min_deg": (-180.0, 180.0),
    "theta_max_deg": (0.0, 360.0),
    "wheel_counts_per_rev": (1, 10_000_000),
    "motor_top_speed_rad_s": (0.1, 100.0),
    "motor_time_constant_s": (0.0, 2.0),
    "motor_accel_limit_rad_s2": (0.1, 1e6),
    "motor_gain_error_std": (0.0, 0.5),
    "wheel_speed_noise_std": (0.0, 10.0),
    "wheel_slip_std": (0.0, 0.5),
    "hinge_friction": (0.0, 10.0),
    "hinge_limit_margin_deg": (0.0, 10.0),
    "plant_step_s": (0.0005, 0.05),
    "roboclaw_baud": (2400, 460800),
    "roboclaw_first_address": (0x80, 0x87),
    "roboclaw_count": (1, 8),
    "roboclaw_reply_latency_s": (0.0, 0.05),
    "roboclaw_gap_discard_s": (0.001, 1.0),
    "roboclaw_battery_v": (0.0, 40.0),
    "battery_drain_v_per_s": (0.0, 10.0),
    "rc_error_bits": (0, 0xFFFFFFFF),
    "rc_error_at_s": (0.0, 1e6),
    "wheel_stall_at_s": (0.0, 1e6),
    "motor_free_current_a": (0.0, 50.0),
    "motor_stall_current_a": (0.0, 50.0),
    "roboclaw_ambient_c": (-40.0, 100.0),
    "roboclaw_heat_c_per_a2": (0.0, 100.0),
    "roboclaw_thermal_tau_s": (0.1, 1e5),
    "roboclaw_ispeed_step_qpps": (0.0, 10000.0),
    "encoder_baud": (1200, 1_000_000),
    "encoder_register": (0, 65535),
    "encoder_counts_per_rev": (2, 65536),
    "hinge_encoder_resolution_deg": (0.0, 45.0),
    "encoder_reply_latency_s": (0.0, 0.05),
    "pose_sensor_rate_hz": (0.0, 50.0),
    "pose_sensor_noise_m": (0.0, 1.0),
    "pose_sensor_noise_deg": (0.0, 45.0),
    "pose_sensor_latency_s": (0.0, 2.0),
}
_SIGN_TUPLES = ("hinge_sides", "encoder_direction")


def _coerce(name: str, value: Any, default: Any) -> Any:
    if isinstance(default, bool) or default is None:
        return value
    if isinstance(default, tuple):
        if not isinstance(value, list | tuple) or len(value) != len(default):
            raise ConfigError(f"{name}: expected a list of {len(default)} items, got {value!r}")
        pairs = enumerate(zip(value, default, strict=True))
        return tuple(_coerce(f"{name}[{i}]", v, d) for i, (v, d) in pairs)
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name}: expected an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ConfigError(f"{name}: expected a finite number, got {value!r}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{name}: expected a string, got {value!r}")
        return value
    return value


def _validate(cfg: PlantConfig) -> None:
    for name, (lo, hi) in _RANGES.items():
        value = getattr(cfg, name)
        if not lo <= value <= hi:
            raise ConfigError(f"{name} = {value} is outside [{lo}, {hi}]")
    for name in _SIGN_TUPLES:
        if any(v not in (-1, 1) for v in getattr(cfg, name)):
            raise ConfigError(f"{name}: every entry must be -1 or +1, got {getattr(cfg, name)}")
    if cfg.theta_min_deg >= cfg.theta_max_deg:
        raise ConfigError("theta_min_deg must be below theta_max_deg")
    seen: set[tuple[int, int]] = set()
    for b, row in enumerate(cfg.wheel_map):
        for w, code in enumerate(row):
            if code == 0:
                continue  # not driven (as the firmware's wheel map): a free-rolling wheel
            controller, channel = divmod(abs(code), 10)
            if controller >= cfg.roboclaw_count or channel not in (1, 2):
                raise ConfigError(f"wheel_map[{b}][{w}] = {code}: expected sign*(10*controller+channel), "
                                  "or 0 for a wheel no motor drives")
            if (controller, channel) in seen:
                raise ConfigError(f"wheel_map[{b}][{w}] = {code}: motor already used by another wheel")
            seen.add((controller, channel))
    first = cfg.roboclaw_first_address
    if cfg.rc_error_address != 0 and not first <= cfg.rc_error_address < first + cfg.roboclaw_count:
        raise ConfigError(f"rc_error_address = {cfg.rc_error_address}: expected 0 (none) or the address of a "
                          "controller on the bus")
    if cfg.wheel_stall:
        stalled_motor(cfg)  # raises on a bad wheel name
    if len(set(cfg.encoder_addresses)) != 3 or any(not 1 <= a <= 247 for a in cfg.encoder_addresses):
        raise ConfigError(f"encoder_addresses must be three distinct Modbus addresses 1..247, got "
                          f"{cfg.encoder_addresses}")
    for i, z in enumerate(cfg.encoder_zero_counts):
        if not 0 <= z < cfg.encoder_counts_per_rev:
            raise ConfigError(f"encoder_zero_counts[{i}] = {z} is outside [0, encoder_counts_per_rev)")
    for i, t in enumerate(cfg.start_theta_deg):
        if not cfg.theta_min_deg <= t <= cfg.theta_max_deg:
            raise ConfigError(f"start_theta_deg[{i}] = {t} is outside the hinge range")


def stalled_motor(cfg: PlantConfig) -> tuple[int, int] | None:
    """(controller index, channel 0/1) of the motor ``wheel_stall`` ("b3w2": block 3, wheel 2) names, per
    the plant's wheel_map; None when no wheel is named."""
    name = cfg.wheel_stall
    if not name:
        return None
    ok = len(name) == 4 and name[0] == "b" and name[2] == "w" and name[1] in "1234" and name[3] in "1234"
    if not ok:
        raise ConfigError(f"wheel_stall = {name!r}: expected a wheel name like \"b3w2\" "
                          "(block 1..4, wheel 1..4)")
    code = cfg.wheel_map[int(name[1]) - 1][int(name[3]) - 1]
    if code == 0:
        raise ConfigError(f"wheel_stall = {name!r}: no motor drives that wheel (wheel_map code 0)")
    return abs(code) // 10, abs(code) % 10 - 1


def load_plant_config(path: str | Path | None = None, **overrides: Any) -> PlantConfig:
    """Read a plant file (the packaged default when ``path`` is None), then apply ``overrides``."""
    file = plant_file(path) if path is not None else DEFAULT_PLANT_FILE
    try:
        with open(file, "rb") as f:
            data: dict[str, Any] = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"plant file not found: {file}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{file}: not valid TOML: {exc}") from None
    data.update(overrides)
    defaults = PlantConfig()
    known = {f.name for f in dataclasses.fields(PlantConfig)} - {"source"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{file}: unknown key(s) {', '.join(unknown)}")
    values: dict[str, Any] = {}
    for name in known:
        if name in data:
            default = getattr(defaults, name)
            if name == "wheel_map":
                rows = data[name]
                if not isinstance(rows, list) or len(rows) != 4:
                    raise ConfigError("wheel_map: expected 4 rows of 4 codes")
                values[name] = tuple(_coerce(f"wheel_map[{i}]", r, (0, 0, 0, 0)) for i, r in enumerate(rows))
            else:
                values[name] = _coerce(name, data[name], default)
    cfg = dataclasses.replace(defaults, source=str(file), **values)
    try:
        _validate(cfg)
    except ConfigError as exc:
        raise ConfigError(f"{file}: {exc}") from None
    return cfg
