"""The wheel works alone: `pip wheel .` makes a platform wheel carrying the native library and the
firmware, and in a fresh venv with only that wheel (and its dependencies) the twin, the demo and a
flash dry run work, with the sample plants and scenarios listed in --help.

It builds the wheel once (setup.py: CMake in build/wheel-native and build/wheel-avr, incremental
after the first time) and makes one venv; a few minutes on a busy machine, most of it pip.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from _support import ROOT, skip_unless_strict


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    for tool in ("cmake", "avr-gcc"):
        if shutil.which(tool) is None:
            skip_unless_strict(f"{tool} is not installed")
    out = tmp_path_factory.mktemp("wheel")
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-w", str(out)],
                           capture_output=True, text=True, check=False, timeout=1800)
    assert built.returncode == 0, built.stdout[-3000:] + built.stderr[-3000:]
    (found,) = out.glob("htetro-*.whl")
    return found


@pytest.fixture(scope="module")
def venv(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    home = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", str(home)], check=True, timeout=300)
    installed = subprocess.run([str(home / "bin" / "python"), "-m", "pip", "install", "-q", str(wheel)],
                               capture_output=True, text=True, check=False, timeout=1800)
    assert installed.returncode == 0, installed.stderr[-3000:]
    yield home


def _htetro(venv: Path, *args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    # Outside the checkout and without its paths: only what the wheel installed can be found.
    hidden = ("PYTHONPATH", "HTETRO_AVR_ELF", "HTETRO_NATIVE_LIB")
    env = {k: v for k, v in os.environ.items() if k not in hidden}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    return subprocess.run([str(venv / "bin" / "htetro"), *args], cwd=cwd, env=env, capture_output=True,
                          text=True, check=False, timeout=600)


def test_the_wheel_is_for_this_platform_and_carries_the_library_the_firmware_and_the_samples(
        wheel: Path) -> None:
    assert wheel.name.endswith("-py3-none-linux_x86_64.whl"), wheel.name
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        tags = z.read(next(n for n in names if n.endswith(".dist-info/WHEEL"))).decode()
    assert "Root-Is-Purelib: false" in tags
    for want in ("htetro/_native/libhtetro_native.so", "htetro/firmware/firmware.hex",
                 "htetro/firmware/firmware.elf", "htetro/data/plant.toml", "htetro/data/scenarios/quick.json",
                 "htetro/data/scenarios/paper.json", "htetro/data/plants/slip.toml"):
        assert want in names, want
    with zipfile.ZipFile(wheel) as z:
        assert z.read("htetro/firmware/firmware.hex").startswith(b":")  # Intel HEX


def test_in_a_fresh_venv_the_twin_the_demo_and_a_flash_dry_run_work(venv: Path, tmp_path: Path) -> None:
    where = _htetro(venv, "--port", "sim", "info", cwd=tmp_path)
    assert where.returncode == 0, where.stderr
    assert "matches this host" in where.stdout and "POWER_ON" in where.stdout
    flash = _htetro(venv, "--port", "/dev/ttyACM0", "flash", "--dry-run", cwd=tmp_path)
    assert flash.returncode == 0, flash.stderr
    assert "avrdude" in flash.stdout and "site-packages/htetro/firmware/firmware.hex" in flash.stdout
    demo = _htetro(venv, "demo", "--scenarios", "quick", "--plant", "slip", "--no-plots", "--out", "out",
                   cwd=tmp_path)
    assert demo.returncode == 0, demo.stdout[-2000:] + demo.stderr[-2000:]
    assert (tmp_path / "out" / "report.md").is_file() and "Traceback" not in demo.stderr


def test_in_a_fresh_venv_help_lists_the_sample_plants_and_scenarios(venv: Path, tmp_path: Path) -> None:
    text = " ".join(_htetro(venv, "demo", "--help", cwd=tmp_path).stdout.split())
    assert "a sample: rough, slip, slow_motors" in text
    assert "a sample: paper, quick" in text
    sweep = " ".join(_htetro(venv, "sweep", "--help", cwd=tmp_path).stdout.split())
    assert "slow_motors" in sweep


def test_the_samples_are_taken_by_name_and_the_paper_set_file_is_the_paper_set() -> None:
    from htetro.sim.config import PlantConfig, load_plant_config, sample_plants
    from htetro.sim.scenarios import PAPER_SET, load_scenarios, sample_scenarios

    assert load_scenarios("paper") == list(PAPER_SET)
    assert [s.name for s in load_scenarios("quick")] and "quick" in sample_scenarios()
    assert load_plant_config("slip").wheel_slip_std == 0.08 != PlantConfig().wheel_slip_std
    for name in sample_plants():
        assert Path(load_plant_config(name).source).name == f"{name}.toml"
