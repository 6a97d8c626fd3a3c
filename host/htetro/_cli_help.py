"""What `htetro COMMAND --help` says beyond its options: a description with the units, and examples.

Kept apart from the parser (cli.py) so the words can be read and changed in one place.
tests/python/test_cli_help.py checks that every command has both, and that no help shows RST markup.
"""

from __future__ import annotations

import argparse
import textwrap
from collections.abc import Callable, Mapping

from ._cli_args import OneLineParser

# command -> (description, examples). The examples are shown as they are (one command a line).
COMMANDS: dict[str, tuple[str, str]] = {
    "ports": (
        "List the serial ports a Mega may be on, with their /dev/serial/by-id names (these survive "
        "re-plugging).",
        "htetro ports",
    ),
    "info": (
        "Connect and print what the firmware says about itself: version and build (the commit it was "
        "built from), protocol hash (checked against this host's), parameter table, reset cause, state, "
        "control period (ms).",
        "htetro --port sim info\nhtetro --port /dev/ttyACM0 --json info",
    ),
    "status": (
        "One telemetry frame in words: state and faults, hinge angles and targets (deg), block 1's "
        "commanded motion (m/s, rad/s), odometry pose (m, deg), wheel speeds (qpps: encoder counts per "
        "second), loop time (us), bus and link counters, firmware time (s).",
        "htetro --port sim status\nhtetro --port /dev/ttyACM0 --json status",
    ),
    "shape": (
        "Reconfigure to three hinge angles T1 T2 T3 in degrees, within theta_min_rad..theta_max_rad "
        "(0..180 deg by default). The shape and the path to it are checked for self-collision first; a "
        "refused shape moves nothing. Waits until the firmware reports it settled: every hinge within "
        "settle_band_rad for settle_ms (1 s by default).",
        "htetro --port sim shape 35 20 90\nhtetro --port /dev/ttyACM0 shape 90 90 90 --wait-timeout 60",
    ),
    "move": (
        "Move the whole robot as a rigid body, the shape held: V is block 1's speed (m/s), PHI the "
        "direction of travel in block 1's frame (rad), OMEGA the turn rate (rad/s). Runs until --for "
        "seconds have passed (then stops) or Ctrl-C.",
        "htetro --port sim move 0.045 -0.785 0 --for 10\nhtetro --port /dev/ttyACM0 move 0 0 0.1 --for 5",
    ),
    "stop": (
        "Stop moving and hold the present shape (the wheels to zero; no fault).",
        "htetro --port /dev/ttyACM0 stop",
    ),
    "estop": (
        "Emergency stop: every wheel to zero at once, and every command that moves is refused until "
        "'htetro clear'.",
        "htetro --port /dev/ttyACM0 estop",
    ),
    "clear": (
        "Clear an e-stop or a latched fault, back to IDLE. A fault whose cause is still there is raised "
        "again; HINGEn_DISAGREES lasts until the encoder is recalibrated.",
        "htetro --port /dev/ttyACM0 clear",
    ),
    "reset-pose": (
        "Set the odometry pose of block 1: X and Y in metres, HEADING in radians (each 0 when left out).",
        "htetro --port sim reset-pose\nhtetro --port /dev/ttyACM0 reset-pose 1.2 0.6 1.5708",
    ),
    "monitor": (
        "Stream telemetry, one line a frame (hinges in deg, wheel speeds in qpps), until Ctrl-C or --for "
        "seconds; also to a CSV file, a PNG plot at the end or an MCAP recording for Foxglove.",
        "htetro --port sim monitor --for 5\n"
        "htetro --port /dev/ttyACM0 monitor --csv run.csv --plot run.png --every 3 --quiet",
    ),
    "bridge": (
        "Serve the robot's telemetry, scene and events to Foxglove (a Foxglove WebSocket server); take "
        "shape/move/stop/e-stop commands from its panels (needs the [viz] extra).",
        "htetro --port sim bridge\nhtetro --port /dev/ttyACM0 bridge --mcap run.mcap --for 600",
    ),
    "dash": (
        "A live dashboard in a browser, with nothing installed: the robot's outline and path, hinge angles "
        "against their targets, state, faults, counters, events, and E-STOP, stop, shape and move "
        "controls; or a recording played back (--mcap, no controls).",
        "htetro --port sim dash              # then open http://127.0.0.1:8000/\n"
        "htetro dash --mcap run.mcap --speed 2",
    ),
    "param": (
        "Read and change the firmware's parameters (each with its unit and range: 'param list').",
        "actions:\n"
        "  list                  every parameter: value, unit, range, default\n"
        "  get NAME              one parameter's value\n"
        "  set NAME VALUE        change one, in force at once (in RAM: 'param save' keeps it)\n"
        "  save                  write every parameter to the EEPROM\n"
        "  load                  read them back from the EEPROM (a corrupt image changes nothing)\n"
        "  reset                 every parameter to its default (not saved)\n"
        "  dump FILE             every value to a JSON file\n"
        "  restore FILE          a dump's values, set and saved (refused for another parameter table)\n"
        "\nexamples:\n"
        "  htetro --port sim param list\n"
        "  htetro --port /dev/ttyACM0 param set settle_ms 500\n"
        "  htetro --port /dev/ttyACM0 param dump params.json",
    ),
    "flash": (
        "Build the firmware (CMake, or PlatformIO where it is set up) and upload it to the Mega on --port "
        "through its bootloader with avrdude (a serial device, socket:// or rfc2217://), its parameters "
        "saved before and restored after. An installed package flashes the firmware it ships.",
        "htetro --port /dev/ttyACM0 flash\nhtetro --port /dev/ttyACM0 flash --dry-run\n"
        "htetro --port socket://127.0.0.1:5761 flash --hex firmware.hex",
    ),
    "sim": (
        "Simulated robot tools. 'sim serve': the twin's USB port on a TCP socket, for every command of "
        "this CLI (htetro --port socket://HOST:PORT ...); its options follow the examples.",
        "htetro sim serve --listen 127.0.0.1:5760 &\nhtetro --port socket://127.0.0.1:5760 shape 35 20 90",
    ),
    "scan": (
        "Scan both buses through the firmware: every Roboclaw address 0x80..0x87 (version, error bits, "
        "main battery in V, temperature in degC, motor currents in A) and every hinge encoder (angle in "
        "deg). An absent device is listed as not present, with what to check: power, address, "
        "multi-unit mode, the pull-up, the baud rate. Refused while the robot moves.",
        "htetro --port sim scan\nhtetro --port /dev/ttyACM0 --json scan",
    ),
    "daemon": (
        "One process owns the robot's link; the CLI, Robot.connect, monitor, dash, bridge and cover "
        "reach it with --port daemon://HOST:PORT, so opening a client never resets the board. Telemetry "
        "and events go to every client; commands run one at a time, named in the log; stop and e-stop "
        "from any client at any time, ahead of everything else.",
        "htetro --port /dev/ttyACM0 daemon --listen 127.0.0.1:7770 &\n"
        "htetro --port daemon://127.0.0.1:7770 status",
    ),
    "mqtt": (
        "Put the robot on an MQTT broker: state, shape, battery, faults and coverage progress published; "
        "start (a coverage of --map), stop, e-stop and shape commands taken; a Home Assistant vacuum "
        "announced by MQTT discovery. Needs the [mqtt] extra.",
        "htetro --port daemon://127.0.0.1:7770 mqtt --mqtt mqtt://127.0.0.1:1883\n"
        "htetro --port sim mqtt --mqtt mqtt://127.0.0.1:1883 --map room.yaml --start 0.5,0.5,0",
    ),
    "calibrate": (
        "Calibrate the hinge encoders: with the robot placed at known hinge angles A B C (deg), work out "
        "each encoder's zero (encN_zero, counts) so that its reading is the placed angle; prints the "
        "zeros that change. --apply sets all three or none and saves them to EEPROM, which also makes "
        "a distrusted encoder trusted again (HINGEn_DISAGREES can then be cleared).",
        "htetro --port sim calibrate hinges --here 90 90 90\n"
        "htetro --port /dev/ttyACM0 calibrate hinges --here 0 0 0 --apply",
    ),
}


_WIDTH = 100


class HelpfulParser(OneLineParser):
    """A command's parser whose help can end with another parser's (``help_tail``): `htetro sim --help`
    shows `sim serve`'s options, built only when the help is asked for."""

    help_tail: Callable[[], str] | None = None

    def format_help(self) -> str:
        text = super().format_help()
        return text if self.help_tail is None else text + "\n" + self.help_tail()


def _serve_help() -> str:
    from .sim import serve

    return serve.build_parser().format_help()


def describe(commands: Mapping[str, argparse.ArgumentParser]) -> None:
    """Give each command's parser its description and examples (shown as written)."""
    for name, parser in commands.items():
        if name not in COMMANDS:
            continue
        description, examples = COMMANDS[name]
        parser.description = textwrap.fill(description, width=_WIDTH)
        parser.epilog = examples if examples.startswith("actions:") else "examples:\n" + "\n".join(
            "  " + line for line in examples.splitlines())
        parser.formatter_class = argparse.RawDescriptionHelpFormatter
        if name == "sim" and isinstance(parser, HelpfulParser):
            parser.help_tail = _serve_help
