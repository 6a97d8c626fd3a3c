"""ROS map_server maps: the YAML keys, the pixel rule (negate, thresholds, trinary/scale/raw), the row order
and the origin, and one clear error for each kind of bad file."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from htetro.coverage.mapfile import FREE, OCCUPIED, UNKNOWN, MapError, interpret, load_map, save_map


def _yaml(tmp: Path, image: str, **over: object) -> Path:
    keys: dict[str, object] = {"image": image, "resolution": 0.05, "origin": "[1.0, -2.0, 0.0]", "negate": 0,
                               "occupied_thresh": 0.65, "free_thresh": 0.196}
    keys.update(over)
    p = tmp / "m.yaml"
    p.write_text("".join(f"{k}: {v}\n" for k, v in keys.items() if v is not None))
    return p


def _pgm(tmp: Path, rows: list[list[int]], name: str = "m.pgm") -> str:
    a = np.array(rows, dtype=np.uint8)
    (tmp / name).write_bytes(f"P5\n{a.shape[1]} {a.shape[0]}\n255\n".encode() + a.tobytes())
    return name


def test_trinary_thresholds_and_negate(tmp_path: Path) -> None:
    # occupancy p = (255 - v) / 255: 254 -> 0.004 free, 205 -> 0.196 unknown (not < free_thresh),
    # 0 -> occupied
    img = _pgm(tmp_path, [[254, 205, 0, 100]])
    m = load_map(_yaml(tmp_path, img))
    assert m.state.tolist() == [[FREE, UNKNOWN, OCCUPIED, UNKNOWN]]  # 100 -> p = 0.608, between
    neg = load_map(_yaml(tmp_path, img, negate=1))
    # with negate p = v / 255: 254 -> occupied, 205 -> 0.804 occupied, 0 -> free, 100 -> 0.39 between
    assert neg.state.tolist() == [[OCCUPIED, OCCUPIED, FREE, UNKNOWN]]


def test_exact_threshold_values_are_neither(tmp_path: Path) -> None:
    # p > occupied_thresh is occupied and p < free_thresh free: equal to a threshold is unknown
    v_occ = 255 - 0.6 * 255  # p = 0.6 exactly
    out = interpret(np.array([[v_occ, 255 - 0.2 * 255]]), None, negate=False, occupied_thresh=0.6,
                    free_thresh=0.2)
    assert out.tolist() == [[-1, -1]]


def test_top_image_row_is_the_highest_y_and_origin_places_cells(tmp_path: Path) -> None:
    img = _pgm(tmp_path, [[0, 254, 254], [254, 254, 254]])  # top-left pixel occupied
    m = load_map(_yaml(tmp_path, img))
    assert m.state[1, 0] == OCCUPIED and m.state[0, 0] == FREE
    # cell (row 1, col 0) has its centre at origin + (0.025, 0.075)
    gx, gy, _ = m.world_to_grid(1.0 + 0.025, -2.0 + 0.075)
    assert (int(gy // m.resolution_m), int(gx // m.resolution_m)) == (1, 0)


def test_origin_yaw_turns_the_map(tmp_path: Path) -> None:
    img = _pgm(tmp_path, [[254, 254]])
    m = load_map(_yaml(tmp_path, img, origin=f"[0.0, 0.0, {math.pi / 2}]"))
    # the map's x axis points along the world's y
    x, y, h = m.grid_to_world(0.1, 0.0, 0.0)
    assert (round(x, 9), round(y, 9), round(h, 9)) == (0.0, 0.1, round(math.pi / 2, 9))
    assert np.allclose(m.world_to_grid(x, y, h), (0.1, 0.0, 0.0))


def test_png_rgb_alpha_scale_and_raw(tmp_path: Path) -> None:
    rgba = np.array([[[254, 254, 254, 255], [0, 0, 0, 255], [120, 120, 120, 255], [120, 120, 120, 0],
                      [254, 254, 254, 0]]], dtype=np.uint8)
    Image.fromarray(rgba, "RGBA").save(tmp_path / "m.png")
    tri = load_map(_yaml(tmp_path, "m.png"))
    # trinary averages every channel, alpha included: a transparent white pixel is (254*3+0)/4 -> unknown
    assert tri.state.tolist() == [[FREE, OCCUPIED, UNKNOWN, UNKNOWN, UNKNOWN]]
    sc = load_map(_yaml(tmp_path, "m.png", mode="scale"))
    assert sc.value[0, 0] == 0 and sc.value[0, 1] == 100
    assert 1 <= sc.value[0, 2] <= 99  # a grey level in between
    assert sc.value[0, 3] == -1       # transparent and in between -> unknown in scale mode
    assert sc.value[0, 4] == 0        # transparent but white: free (the thresholds come first)
    Image.fromarray(np.array([[0, 100, 255, 30]], dtype=np.uint8), "L").save(tmp_path / "r.png")
    raw = load_map(_yaml(tmp_path, "r.png", mode="raw"))
    assert raw.value.tolist() == [[0, 100, -1, 30]]
    assert raw.state.tolist() == [[FREE, OCCUPIED, UNKNOWN, UNKNOWN]]  # 30 % is between 19.6 and 65


def test_save_map_round_trip(tmp_path: Path) -> None:
    state = np.array([[FREE, OCCUPIED], [UNKNOWN, FREE]], dtype=np.int8)
    m = load_map(save_map(tmp_path / "x.yaml", state, 0.1, (0.5, 0.5, 0.0)))
    assert m.state.tolist() == state.tolist()
    assert m.resolution_m == 0.1 and m.origin == (0.5, 0.5, 0.0)


@pytest.mark.parametrize("over, message", [
    ({"resolution": None}, "missing map_server key(s) resolution"),
    ({"resolution": -1}, "resolution must be positive"),
    ({"origin": "[0, 0]"}, "origin must be [x, y, yaw]"),
    ({"negate": 2}, "negate must be 0 or 1"),
    ({"free_thresh": 0.9}, "free_thresh <= occupied_thresh"),
    ({"mode": "fancy"}, "mode must be one of"),
    ({"image": "nope.pgm"}, "map image"),
])
def test_bad_map_files_say_what_is_wrong(tmp_path: Path, over: dict[str, object], message: str) -> None:
    img = _pgm(tmp_path, [[254]])
    over = {"image": img, **over}
    with pytest.raises(MapError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")
                       .replace("]", r"\]")):
        load_map(_yaml(tmp_path, **over))  # type: ignore[arg-type]


def test_not_an_image_and_no_yaml(tmp_path: Path) -> None:
    (tmp_path / "bad.pgm").write_text("hello")
    with pytest.raises(MapError, match="cannot decode"):
        load_map(_yaml(tmp_path, "bad.pgm"))
    with pytest.raises(MapError, match="cannot read map"):
        load_map(tmp_path / "missing.yaml")
