"""The native twin and the AVR binary are one firmware: what they report about themselves agrees."""

from __future__ import annotations

from _support import skip_unless_strict
from htetro.sim.avr_fut import AvrFirmware, default_elf_path, simavr_available
from htetro.sim.host import SimHost
from htetro.sim.world import World


def test_the_native_and_the_avr_build_report_one_parameter_table_hash() -> None:
    # Issue 9 item 9: the hash covered the row structs' bytes, padding included (0x5E25 native, 0xACA6 AVR).
    if not simavr_available() or not default_elf_path().exists():
        skip_unless_strict("simavr harness or firmware.elf not built")
    hashes = {}
    for name, world in (("native", World()), ("avr", World(fut=AvrFirmware()))):
        try:
            hashes[name] = SimHost(world).connect(telemetry_every_cycles=0).param_table_hash
        finally:
            world.close()
    assert hashes["native"] == hashes["avr"] != 0, {k: f"0x{v:04X}" for k, v in hashes.items()}


def board_limits() -> dict[str, int]:
    """The constants of firmware/core/board_limits.h, read from the header."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "firmware" / "core" / "board_limits.h").read_text()
    return {name: int(value) for name, value in re.findall(r"constexpr \w+ (k\w+) = (\d+);", text)}


def test_the_avr_image_allocates_the_rings_the_twin_simulates() -> None:
    # Issue 9: the twin had 64-byte rings and a 500 ms watchdog against 256/64/32 bytes and 250 ms on the
    # board. Both now take board_limits.h; here the ELF's own buffers are measured against it.
    import shutil
    import subprocess

    nm = shutil.which("avr-nm")
    if nm is None or not default_elf_path().exists():
        skip_unless_strict("avr-nm or firmware.elf missing")
    out = subprocess.run([nm, "-S", "-C", str(default_elf_path())], capture_output=True, text=True,
                         check=True).stdout
    sizes = {line.split()[-1].split("::")[-1]: int(line.split()[1], 16) for line in out.splitlines()
             if line.count(" ") >= 3 and "::" in line}
    limits = board_limits()
    for port in ("host", "roboclaw", "encoder"):
        for direction in ("rx", "tx"):
            want = limits[f"k{port.capitalize()}{direction.capitalize()}Bytes"]
            assert sizes[f"{port}_{direction}"] == want, (port, direction)
    assert limits["kWatchdogTimeoutMs"] == 250


def firmware_defaults() -> dict[str, float]:
    """Every parameter's default as the firmware reports it (the native twin, over the protocol)."""
    from htetro import _protocol as p

    world = World()
    try:
        host = SimHost(world)
        hello = host.connect(telemetry_every_cycles=0)
        out: dict[str, float] = {}
        for i in range(hello.param_count):
            info = host.request(p.ParamInfoReq(index=i))
            assert isinstance(info, p.ParamInfo)
            out[info.name] = info.default_value
        return out
    finally:
        world.close()


def test_the_plant_file_the_firmware_defaults_and_the_python_reference_agree() -> None:
    # Issue 9: one source per constant in the firmware (constants.h); here every copy outside it.
    import math
    import struct
    import tomllib

    from htetro import _protocol as p
    from htetro import native, reference
    from htetro.sim.config import DEFAULT_PLANT_FILE, PlantConfig

    def f32(x: float) -> float:
        return struct.unpack("<f", struct.pack("<f", x))[0]

    plant = tomllib.loads(DEFAULT_PLANT_FILE.read_text())
    fw = firmware_defaults()
    ref = reference.RefGeometry()
    cfg = PlantConfig()
    header = board_constants()
    rows = {
        # name: (plant.toml, PlantConfig default, firmware parameter, reference, htetro.native, constants.h)
        "block size": (plant["block_size_m"], cfg.block_size_m, fw["block_size_m"], ref.block_size_m,
                       native.DEFAULT_BLOCK_SIZE_M, header["kNominalBlockSizeM"]),
        "wheel radius": (plant["wheel_radius_m"], cfg.wheel_radius_m, fw["wheel_radius_m"],
                         ref.wheel_radius_m, native.DEFAULT_WHEEL_RADIUS_M, header["kNominalWheelRadiusM"]),
        "wheel distance": (plant["wheel_dist_m"], cfg.wheel_dist_m, fw["wheel_dist_m"], ref.wheel_distance_m,
                           native.DEFAULT_WHEEL_DISTANCE_M, header["kNominalWheelDistanceM"]),
        "wheel cpr": (plant["wheel_counts_per_rev"], cfg.wheel_counts_per_rev, fw["wheel_cpr"], 8256.0,
                      native.ENCODER_COUNTS_PER_REV, header["kNominalWheelCpr"]),
        "motor top speed": (plant["motor_top_speed_rad_s"], cfg.motor_top_speed_rad_s, fw["motor_max_rad_s"],
                            None, None, header["kNominalMotorMaxRadS"]),
        "theta max": (math.radians(plant["theta_max_deg"]), math.radians(cfg.theta_max_deg),
                      fw["theta_max_rad"], math.pi, None, None),
        "theta min": (math.radians(plant["theta_min_deg"]), math.radians(cfg.theta_min_deg),
                      fw["theta_min_rad"], 0.0, None, None),
        "roboclaw baud": (plant["roboclaw_baud"], cfg.roboclaw_baud, fw["rc_baud"], None, None, None),
        "encoder baud": (plant["encoder_baud"], cfg.encoder_baud, fw["enc_baud"], None, None, None),
        "encoder cpr": (plant["encoder_counts_per_rev"], cfg.encoder_counts_per_rev, fw["enc_cpr"],
                        None, None, None),
        "path margin": (None, None, fw["path_margin_m"], reference.PATH_CLEARANCE_M,
                        native.DEFAULT_PATH_MARGIN_M, None),
        "path step": (None, None, fw["path_step_rad"], None, native.DEFAULT_PATH_STEP_RAD, None),
    }
    assert reference.wheel_rad_s_to_qpps.__defaults__ == (8256.0, 1)
    for name, values in rows.items():
        known = [f32(float(v)) for v in values if v is not None]
        assert len(set(known)) == 1, (name, values)
    sides = (plant["hinge_sides"], list(cfg.hinge_sides), [fw[f"hinge{i}_side"] for i in (1, 2, 3)],
             list(ref.hinge_sides), list(native.DEFAULT_HINGE_SIDES),
             [header[f"kNominalHinge{i}Side"] for i in (1, 2, 3)])
    assert all(list(map(float, s)) == [-1.0, 1.0, 1.0] for s in sides), sides
    # The counts: hinges, blocks, wheels, Roboclaws, as the plant, the protocol and constants.h have them.
    telemetry = {f.name: f.count for f in p.Telemetry.FIELDS}
    assert len(plant["hinge_sides"]) == telemetry["theta_rad"] == header["kHingeCount"] == 3
    assert len(plant["wheel_map"]) == header["kBlockCount"] == 4
    assert sum(len(r) for r in plant["wheel_map"]) == telemetry["wheel_cmd_qpps"] == header["kWheelCount"]
    assert plant["roboclaw_count"] == cfg.roboclaw_count == header["kRoboclawCount"] == 8
    assert header["kRoboclawCount"] * header["kRoboclawChannelCount"] == header["kWheelCount"]


def board_constants() -> dict[str, float]:
    """The numbers of firmware/core/constants.h (the expressions in it are simple: literals, a - b, a * b)."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "firmware" / "core" / "constants.h").read_text()
    out: dict[str, float] = {}
    for name, expr in re.findall(r"constexpr \w+ (k\w+) = ([^;]+);", text):
        expr = re.sub(r"(\d)f\b", r"\1", expr)
        out[name] = float(eval(expr, {}, dict(out)))  # our own header: literals and names above
    return out
