"""What a newcomer reads first: `htetro COMMAND --help` describes the command with its units and shows
examples; `htetro status` on a fresh twin does not greet with a fault."""

from __future__ import annotations

import argparse
import re

import pytest

from _support import require, sim_available
from htetro.cli import build_parser, main

needs_sim = require(sim_available(), "the simulated robot cannot start")


def _commands() -> list[str]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return list(action.choices)


def _help(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    with pytest.raises(SystemExit) as done:
        main([*argv, "--help"])
    assert done.value.code in (0, None)
    return capsys.readouterr().out


def test_every_command_is_listed() -> None:
    # The list the help tests below go over; a new command joins it by being added to the parser.
    assert {"info", "status", "shape", "move", "param", "flash", "sim", "demo", "sweep", "cover"} <= set(
        _commands())


@pytest.mark.parametrize("command", _commands())
def test_every_command_has_a_description_and_examples_and_no_markup(
        command: str, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["sim", "serve"] if command == "sim" else [command]
    for args in ([command], argv):
        text = _help(capsys, *args)
        # the description: the paragraph between the usage and the first list of arguments
        description = re.split(r"\n\n", text.split("\n\n", 1)[1], maxsplit=1)[0]
        assert len(description) > 40 and not description.startswith(("options:", "positional")), text
        examples = text.split("examples:\n", 1)
        assert len(examples) == 2, f"htetro {' '.join(args)} --help shows no examples"
        runs_it = re.compile(r"^\s*htetro( \S+)* " + re.escape(" ".join(args)) + r"( |$)")
        assert any(runs_it.match(line) for line in examples[1].splitlines()), examples[1]
        assert "`" not in text, f"htetro {' '.join(args)} --help shows markup"


@pytest.mark.parametrize(("command", "units"), [
    ("shape", ["degrees"]), ("move", ["m/s", "rad", "rad/s", "seconds"]),
    ("reset-pose", ["metres", "radians"]),
    ("status", ["deg", "m/s", "qpps", "us"]), ("monitor", ["seconds", "deg", "qpps"]),
    ("info", ["ms"]), ("cover", ["metres", "radians"]),
])
def test_commands_that_take_or_give_numbers_name_their_units(
        command: str, units: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    text = _help(capsys, command)
    assert [u for u in units if u not in text] == []


def test_param_help_says_what_each_action_does(capsys: pytest.CaptureFixture[str]) -> None:
    text = _help(capsys, "param")
    actions = text.split("actions:\n", 1)[1]
    for action in ("list", "get", "set", "save", "load", "reset", "dump", "restore"):
        line = next((ln for ln in actions.splitlines() if ln.split()[:1] == [action]), "")
        assert len(line.split()) >= 4, f"param {action}: {line!r}"


def test_sim_help_shows_the_options_of_sim_serve(capsys: pytest.CaptureFixture[str]) -> None:
    text = _help(capsys, "sim")
    for option in ("--listen", "--realtime", "--avr", "--bootloader", "--capture", "--plant", "--seed"):
        assert option in text


@needs_sim
def test_a_fresh_twin_reports_no_fault_and_explains_its_default_parameters(
        capsys: pytest.CaptureFixture[str]) -> None:
    # Its EEPROM is blank, so the firmware sets PARAMS_DEFAULTED: a note there, not a fault.
    assert main(["--port", "sim", "--sim-speed", "10", "status"]) == 0
    out = capsys.readouterr().out
    assert "faults: none" in out
    note = next(line for line in out.splitlines() if "PARAMS_DEFAULTED" in line)
    assert note.startswith("note") and "fresh twin" in note and "param save" in note
    assert main(["--port", "sim", "--sim-speed", "10", "--json", "status"]) == 0
    assert "PARAMS_DEFAULTED" in capsys.readouterr().out  # the machine-readable form keeps the bit
