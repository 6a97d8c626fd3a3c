"""Bad maps and options for ``htetro cover``: each refused with one line before the allocation it implies
(an oversized image header, a binary or alias-bomb YAML, a clearance of 1e9), and the sample maps that
ship with the package, so the README's commands run as written."""

from __future__ import annotations

import json
import re
import shlex
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from htetro.coverage import cli, maps
from htetro.coverage.mapfile import (
    MAX_IMAGE_PIXELS,
    MAX_PLAN_CELLS,
    MAX_YAML_BYTES,
    MapError,
    OccupancyMap,
    crop_to_free,
    load_map,
    save_map,
)
from htetro.coverage.planner import MAX_CLEARANCE_M, PlanError, Planner, PlannerOptions

README = Path(__file__).resolve().parents[2] / "README.md"


def _yaml(tmp: Path, image: str = "m.pgm", resolution: float = 0.05, extra: str = "") -> Path:
    p = tmp / "m.yaml"
    p.write_text(f"image: {image}\nresolution: {resolution}\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
                 f"occupied_thresh: 0.65\nfree_thresh: 0.196\n{extra}")
    return p


def _pgm_header_only(tmp: Path, w: int, h: int, name: str = "m.pgm") -> None:
    (tmp / name).write_bytes(f"P5\n{w} {h}\n255\n".encode() + b"\xfe" * 64)


def _cover(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    try:
        code = cli.main(argv)
    except SystemExit as exc:  # the option parser's own refusal
        code = int(exc.code or 0)
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    return code, err


def _peak_bytes(fn: object) -> int:
    tracemalloc.start()
    try:
        with pytest.raises(MapError):
            fn()  # type: ignore[operator]
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_a_huge_image_header_is_refused_before_decoding(tmp_path: Path) -> None:
    _pgm_header_only(tmp_path, 20000, 20000)
    y = _yaml(tmp_path)
    with pytest.raises(MapError, match=f"more than {MAX_IMAGE_PIXELS} pixels"):
        load_map(y)
    _pgm_header_only(tmp_path, 9000, 9000)
    with pytest.raises(MapError, match=r"9000 x 9000 pixels is more than"):
        load_map(y)
    # 400 M pixels would be 3.2 GB as float64; the refusal allocates next to nothing.
    assert _peak_bytes(lambda: load_map(y)) < 2_000_000


def test_6000_square_at_1_cm_is_refused(tmp_path: Path) -> None:
    _pgm_header_only(tmp_path, 6000, 6000)
    with pytest.raises(MapError, match="more than"):
        load_map(_yaml(tmp_path, resolution=0.01))
    assert MAX_IMAGE_PIXELS < 6000 * 6000


def test_a_binary_yaml_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "m.yaml"
    p.write_bytes(bytes(np.random.default_rng(3).integers(0, 256, 4000, dtype=np.uint8)))
    with pytest.raises(MapError, match="not a text file"):
        load_map(p)
    p.write_bytes(b"image: m.pgm\x00\x01\nresolution: 0.05\n")
    with pytest.raises(MapError, match="not a text file"):
        load_map(p)


def test_an_alias_bomb_is_refused_at_once(tmp_path: Path) -> None:
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for k in range(1, 10):
        lines.append(f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]")
    p = _yaml(tmp_path, extra="\n".join(lines) + "\n")
    t0 = time.perf_counter()
    with pytest.raises(MapError, match="anchors and aliases"):
        load_map(p)
    assert time.perf_counter() - t0 < 1.0


def test_an_oversized_yaml_and_a_directory_are_refused(tmp_path: Path) -> None:
    p = _yaml(tmp_path, extra="# " + "x" * MAX_YAML_BYTES + "\n")
    with pytest.raises(MapError, match="too big for a map YAML"):
        load_map(p)
    with pytest.raises(MapError, match="not a regular file"):
        load_map(tmp_path)
    (tmp_path / "d.pgm").mkdir()
    with pytest.raises(MapError, match="not a regular file"):
        load_map(_yaml(tmp_path, image="d.pgm"))


@pytest.mark.parametrize("res", [0.001, 0.5, 1e9])
def test_resolution_outside_the_limits(tmp_path: Path, res: float) -> None:
    (tmp_path / "m.pgm").write_bytes(b"P5\n2 2\n255\n" + b"\xfe" * 4)
    with pytest.raises(MapError, match=r"outside 0\.01 \.\. 0\.1 m"):
        load_map(_yaml(tmp_path, resolution=res))


@pytest.mark.parametrize("image", ["[1, 2]", "{a: 1}", "''"])
def test_image_that_is_not_a_name(tmp_path: Path, image: str) -> None:
    with pytest.raises(MapError, match="image must be a file name"):
        load_map(_yaml(tmp_path, image=image))


def test_crop_keeps_every_cell_in_its_place_and_refuses_a_floor_too_big(tmp_path: Path) -> None:
    state = np.full((300, 400), -1, dtype=np.int8)
    state[100:140, 200:260] = 100
    state[101:139, 201:259] = 0
    y = save_map(tmp_path / "slam.yaml", state, 0.05, origin=(-3.0, 2.0, 0.4))
    occ = load_map(y)
    small = crop_to_free(occ)
    assert (small.height, small.width) == (40, 60)
    gx, gy = (201 + 0.5) * 0.05, (101 + 0.5) * 0.05
    wx, wy, _ = occ.grid_to_world(gx, gy)
    sx, sy, _ = small.world_to_grid(wx, wy)
    assert small.state[int(sy // 0.05), int(sx // 0.05)] == 0
    assert (math_close(sx, 1.5 * 0.05) and math_close(sy, 1.5 * 0.05))
    big = OccupancyMap(state=np.zeros((700, 700), np.int8), value=np.zeros((700, 700), np.int8),
                       resolution_m=0.05, origin=(0.0, 0.0, 0.0))
    assert MAX_PLAN_CELLS < 700 * 700
    with pytest.raises(MapError, match="more than the planner's"):
        crop_to_free(big)
    with pytest.raises(PlanError, match="more than the planner's"):
        Planner(big)
    none_free = OccupancyMap(state=np.full((5, 5), 100, np.int8), value=np.full((5, 5), 100, np.int8),
                             resolution_m=0.05, origin=(0.0, 0.0, 0.0))
    with pytest.raises(MapError, match="no free cell"):
        crop_to_free(none_free)


def math_close(a: float, b: float) -> bool:
    return abs(a - b) < 1e-9


@pytest.mark.parametrize("opt,value,message", [
    ("--clearance", "1e9", "--clearance is 0 .. 0.3 m"),
    ("--clearance", "-0.01", "--clearance is 0 .. 0.3 m"),
    ("--speed", "50", "--speed is 0.001 .. 1 m/s"),
    ("--speed", "nan", "--speed"),
])
def test_a_bad_option_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], opt: str,
                                             value: str, message: str) -> None:
    code, err = _cover(["--example", "room", "--out", str(tmp_path), "--plan-only", opt, value], capsys)
    assert code == 2
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "room.yaml").exists()  # refused before anything was written


def test_the_planner_api_refuses_a_huge_clearance_too() -> None:
    occ = crop_to_free(load_map(maps.room().save(Path(__import__("tempfile").mkdtemp()))))
    with pytest.raises(PlanError, match=f"more than {MAX_CLEARANCE_M:g} m"):
        Planner(occ, options=PlannerOptions(clearance_m=1e9))


def test_bad_maps_through_the_cli_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _pgm_header_only(tmp_path, 20000, 20000)
    code, err = _cover(["--map", str(_yaml(tmp_path)), "--start", "0.5,0.5,0", "--out",
                        str(tmp_path / "o"), "--plan-only"], capsys)
    assert code == 2 and len(err) == 1 and err[0].startswith("htetro cover: "), err
    code, err = _cover(["--map", str(_yaml(tmp_path)), "--out", str(tmp_path / "o"), "--plan-only"], capsys)
    assert code == 2 and len(err) == 1 and "--start" in err[0], err


def test_every_example_writes_a_map_that_loads(tmp_path: Path) -> None:
    for name, make in maps.EXAMPLES.items():
        g = make()
        occ = load_map(g.save(tmp_path))
        assert occ.free.sum() > 0, name
        x, y, _ = g.start
        gx, gy, _ = occ.world_to_grid(x, y)
        assert occ.free[int(gy // occ.resolution_m), int(gx // occ.resolution_m)], name


def test_example_room_plans_from_its_own_start(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, err = _cover(["--example", "room", "--out", str(tmp_path), "--plan-only"], capsys)
    assert code == 0, err
    assert (tmp_path / "room.yaml").is_file() and (tmp_path / "room.pgm").is_file()
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["predicted_coverage_of_reachable"] > 0.95


def _readme_cover_commands() -> list[str]:
    text = README.read_text()
    sec = text[text.index("## Area coverage"):]
    block = sec[sec.index("```sh") + 5: sec.index("```", sec.index("```sh") + 5)]
    return [ln.split("#", 1)[0].strip() for ln in block.splitlines() if ln.strip().startswith("htetro cover")]


def test_the_readme_cover_commands_run_as_written(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """In order, in one directory: the first writes the sample map the others use. Runs that drive the
    twin or a robot are checked up to the plan (``--plan-only`` added): the map and every option must be
    accepted as written."""
    monkeypatch.chdir(tmp_path)
    cmds = _readme_cover_commands()
    assert cmds and "--example" in cmds[0]
    for cmd in cmds:
        argv = shlex.split(cmd)[2:]
        if "--port" in argv:  # a real robot's port: only the parsing and the map are checked here
            k = argv.index("--port")
            del argv[k:k + 2]
        if "--plant" in argv:
            k = argv.index("--plant")
            del argv[k:k + 2]
        if "--plan-only" not in argv:
            argv.append("--plan-only")
        code, err = _cover(argv, capsys)
        assert code == 0, (cmd, err)
        out = Path(argv[argv.index("--out") + 1])
        assert (out / "report.json").is_file(), cmd
        assert re.search(r"plan (any|I|O|tetrominoes)", err[-1]), err
