"""platformio.ini, read by PlatformIO's own config reader, names real sources; what PlatformIO
builds is the same firmware.

`pio project config --json-output` only parses the file (with .pio-local/platformio.ini when
tools/pio_local.sh wrote it). The checks pin what a user of `pio run -e mega` / `pio test -e
native` relies on: both environments exist, their source filters and test folder point at real
folders with the files CMake builds, and the Mega flags match the CMake toolchain. `make test`
runs `pio run -e mega` before pytest: its ELF boots in simavr like CMake's and both carry the
commit as build id; the doctest runner's "pio" reporter is what PlatformIO's reader parses.
"""

from __future__ import annotations

import configparser
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from _support import skip_unless_strict

ROOT = Path(__file__).resolve().parents[2]
SRAM_PLAN = Path("firmware/arduino/sram.ini")  # read by platformio.ini (extra_configs) and CMake
Config = dict[str, dict[str, object]]


def _pio_command() -> list[str] | None:
    exe = shutil.which("pio") or shutil.which("platformio")
    if exe:
        return [exe]
    try:
        import platformio  # noqa: F401
    except ImportError:
        return None
    return [sys.executable, "-m", "platformio"]


def _load(project_dir: Path) -> Config:
    cmd = _pio_command()
    if cmd is None:
        skip_unless_strict("PlatformIO is not installed (pip install -e .[dev])")
    out = subprocess.run([*cmd, "project", "config", "-d", str(project_dir), "--json-output"],
                         check=True, capture_output=True, text=True, timeout=120).stdout
    return {section: dict(options) for section, options in json.loads(out)}


def _as_list(value: object) -> list[str]:
    if isinstance(value, list):
        return [str(v) for v in value]
    return [] if value is None else str(value).split()


def _filter_dirs(value: object) -> list[str]:
    """Folders included by a build_src_filter such as `-<*> +<core/*.cpp>`."""
    return re.findall(r"\+<([^>*]+)/\*\.cpp>", " ".join(_as_list(value)))


def _toolchain_cxx_flags() -> set[str]:
    text = (ROOT / "firmware/cmake/avr-gcc.cmake").read_text()
    common = re.search(r'set\(_avr_common "([^"]*)"\)', text)
    cxx = re.search(r'set\(CMAKE_CXX_FLAGS_INIT "\$\{_avr_common\} ([^"]*)"\)', text)
    assert common and cxx, "toolchain file layout changed: update this test"
    flags = set(common.group(1).split()) | set(cxx.group(1).split())
    # -mmcu and the -D board macros come from PlatformIO's board definition.
    return {f for f in flags if not f.startswith(("-mmcu", "-D"))}


def problems(config: Config, project_dir: Path) -> list[str]:
    """Everything wrong with the two environments; empty when all is well."""
    found: list[str] = []
    top = config.get("platformio", {})
    src_dir = Path(str(top.get("src_dir", project_dir / "src")))
    test_dir = Path(str(top.get("test_dir", project_dir / "test")))
    mega, native = config.get("env:mega"), config.get("env:native")
    if mega is None or native is None:
        return [f"missing environment(s): {sorted(k for k in config if k.startswith('env:'))}"]

    # The stock platforms, or the local ones of tools/pio_local.sh (symlink://.../platform-*).
    if mega.get("platform") not in ("atmelavr", f"symlink://{ROOT}/tools/pio/platform-avr") \
            or mega.get("board") != "megaatmega2560":
        found.append("env:mega is not atmelavr / megaatmega2560")
    if "arduino" not in _as_list(mega.get("framework")):
        found.append("env:mega does not use the arduino framework")
    if native.get("platform") not in ("native", f"symlink://{ROOT}/tools/pio/platform-native"):
        found.append("env:native is not platform native")

    # env:native: the core comes in as a library with its own flags; the source filter adds the
    # simulated board that test_sim_board.cpp checks (as CMake adds it to htetro_tests).
    native_libs = " ".join(_as_list(native.get("lib_deps")))
    if "symlink://firmware/core" not in native_libs:
        found.append("env:native does not link the core library (firmware/core)")
    elif not (project_dir / "firmware/core/library.json").is_file():
        found.append("env:native: firmware/core/library.json is missing")
    native_filter = " ".join(_as_list(native.get("build_src_filter")))
    if "+<native/sim_board.cpp>" not in native_filter:
        found.append("env:native does not build native/sim_board.cpp")
    elif not (src_dir / "native/sim_board.cpp").is_file():
        found.append(f"env:native: {src_dir / 'native/sim_board.cpp'} has no .cpp files")
    if native.get("build_src_flags"):
        found.append("env:native has build_src_flags: they reach the tests too")

    for name, env, wanted in (("mega", mega, {"core", "arduino"}), ("native", native, set())):
        dirs = set(_filter_dirs(env.get("build_src_filter")))
        if dirs != wanted:
            found.append(f"env:{name} builds {sorted(dirs)}, expected {sorted(wanted)}")
        for d in dirs:
            if not any((src_dir / d).glob("*.cpp")):
                found.append(f"env:{name}: {src_dir / d} has no .cpp files")
        includes = re.findall(r"-I\s*(\S+)", " ".join(_as_list(env.get("build_flags"))))
        for inc in includes:
            if not (project_dir / inc).is_dir():
                found.append(f"env:{name}: include folder {inc} does not exist")

    mega_flags = {flag for key in ("build_flags", "build_src_flags")
                  for flag in " ".join(_as_list(mega.get(key))).split()}
    missing = _toolchain_cxx_flags() - mega_flags
    if missing:
        found.append(f"env:mega lacks the CMake toolchain flags {sorted(missing)}")
    if "-std=gnu++11" not in _as_list(mega.get("build_unflags")):
        found.append("env:mega does not unflag the framework's -std=gnu++11")
    found += _sram_plan_problems(mega, mega_flags, project_dir)

    # doctest, or offline its runner minus the registry download (tests/native/test_custom_runner.py)
    if native.get("test_framework") not in ("doctest", "custom") or (
            native.get("test_framework") == "custom" and not (test_dir / "test_custom_runner.py").is_file()):
        found.append("env:native does not use doctest")
    tests = sorted(p.name for p in test_dir.glob("test_*.cpp"))
    if not tests or not (test_dir / "main.cpp").is_file():
        found.append(f"test_dir {test_dir} holds no doctest runner and test_*.cpp files")
    return found


def _sram_plan_problems(mega: dict[str, object], mega_flags: set[str], project_dir: Path) -> list[str]:
    """env:mega links by the SRAM plan (firmware/arduino/sram.ini) and reports RAM against its budget."""
    parser = configparser.ConfigParser()
    if not parser.read(project_dir / SRAM_PLAN):
        return [f"no SRAM plan {SRAM_PLAN}"]
    plan = parser["htetro_sram"]
    found = [f"env:mega does not link {section} at the plan's {plan[key]}"
             for section, key in ((".noinit", "noinit_address"), (".data", "data_address"))
             if f"-Wl,--section-start={section}={plan[key]}" not in mega_flags]
    if str(mega.get("board_upload.maximum_ram_size")) != plan["static_budget_bytes"]:
        found.append("env:mega's board_upload.maximum_ram_size is not the plan's static budget")
    return found


def test_both_envs_name_real_sources_tests_and_the_cmake_flags() -> None:
    config = _load(ROOT)
    assert problems(config, ROOT) == []
    top = config["platformio"]
    assert Path(str(top["src_dir"])) == ROOT / "firmware"
    assert Path(str(top["test_dir"])) == ROOT / "tests/native"


def _project_with(tmp_path: Path, platformio_ini: str) -> None:
    """An otherwise empty project with this platformio.ini and the SRAM plan it reads."""
    (tmp_path / "platformio.ini").write_text(platformio_ini)
    (tmp_path / SRAM_PLAN).parent.mkdir(parents=True)
    shutil.copy(ROOT / SRAM_PLAN, tmp_path / SRAM_PLAN)


def test_the_check_catches_a_config_pointing_at_missing_folders(tmp_path: Path) -> None:
    # The same file in an empty project: every folder it names is missing.
    _project_with(tmp_path, (ROOT / "platformio.ini").read_text())
    found = problems(_load(tmp_path), tmp_path)
    assert any("has no .cpp files" in p for p in found)
    assert any("test_dir" in p for p in found)
    assert any("include folder" in p for p in found)


def test_the_check_catches_a_missing_env(tmp_path: Path) -> None:
    text = (ROOT / "platformio.ini").read_text()
    _project_with(tmp_path, text.replace("[env:native]", "[env:pc]"))
    assert any("missing environment" in p for p in problems(_load(tmp_path), tmp_path))


def test_the_check_catches_a_link_or_ram_total_off_the_sram_plan(tmp_path: Path) -> None:
    text = (ROOT / "platformio.ini").read_text()
    broken = text.replace("${htetro_sram.noinit_address}", "0x801200").replace(
        "${htetro_sram.static_budget_bytes}", "8192")
    _project_with(tmp_path, broken)
    found = problems(_load(tmp_path), tmp_path)
    assert any(".noinit at the plan's" in p for p in found)
    assert any("maximum_ram_size" in p for p in found)


def test_the_check_catches_core_flags_reaching_the_tests(tmp_path: Path) -> None:
    text = (ROOT / "platformio.ini").read_text()
    broken = text.replace("test_build_src = yes", "test_build_src = yes\nbuild_src_flags = -fno-exceptions")
    _project_with(tmp_path, broken)
    assert any("build_src_flags" in p for p in problems(_load(tmp_path), tmp_path))


def test_the_pio_reporter_is_what_platformios_doctest_reader_parses() -> None:
    runner = ROOT / "build/native/htetro_tests"
    if not runner.exists():
        skip_unless_strict("build/native/htetro_tests not built (`make native`)")
    try:
        from platformio.test.result import TestStatus
        from platformio.test.runners.doctest import DoctestTestCaseParser
    except ImportError:
        skip_unless_strict("PlatformIO is not installed (pip install -e .[dev])")
    chosen = "-tc=*CRC*,*crc*"
    count_out = subprocess.run([str(runner), chosen, "--count"], capture_output=True, text=True,
                               check=True).stdout
    expected = int(re.search(r"unskipped test cases passing the current filters: (\d+)", count_out)[1])
    out = subprocess.run([str(runner), chosen, "--reporters=pio"], capture_output=True, text=True,
                         check=True).stdout
    parser = DoctestTestCaseParser()
    cases = [c for c in (parser.parse(line + "\n") for line in out.splitlines()) if c is not None]
    assert expected > 0 and len(cases) == expected
    assert all(c.status == TestStatus.PASSED and c.source is not None for c in cases)
    assert "[doctest] Status: SUCCESS!" in out
    assert len(out.splitlines()) < 8 * expected     # one block per case, not one line per assertion


def _in_git() -> bool:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                              check=False).returncode == 0
    except OSError:
        return False


def _is_a_commit(build_id: int) -> bool:
    """The build id names a commit of this repository (the one it was built from; a build older
    than HEAD still passes, so a stale build does not fail a test run that rebuilt nothing)."""
    probe = subprocess.run(["git", "rev-parse", "--verify", "--quiet", f"{build_id:08x}^{{commit}}"],
                           cwd=ROOT, capture_output=True, check=False)
    return probe.returncode == 0


@pytest.mark.parametrize("elf", ["build/avr/firmware.elf", ".pio/build/mega/firmware.elf"],
                         ids=["cmake", "platformio"])
def test_the_firmware_of_either_build_boots_in_simavr_with_the_commit_as_build_id(elf: str) -> None:
    from htetro import _protocol as p
    from htetro.sim.avr_fut import AvrFirmware, simavr_available
    from htetro.sim.host import SimHost
    from htetro.sim.world import World

    path = ROOT / elf
    if not simavr_available() or not path.exists():
        skip_unless_strict(f"{elf} or libhtetro_simavr.so not built (`make avr`, `make test-pio`)")
    world = World(fut=AvrFirmware(path))
    try:
        hello = SimHost(world).connect(telemetry_every_cycles=0)
    finally:
        world.close()
    assert hello.protocol_hash == p.PROTOCOL_HASH
    assert hello.reset_cause == p.ResetCause.POWER_ON
    if _in_git():
        assert hello.build_id != 0 and _is_a_commit(hello.build_id), f"build id {hello.build_id:08x}"
