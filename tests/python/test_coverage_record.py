"""``htetro cover --mcap FILE``: the run recorded for Foxglove, the map as a grid, the covered cells as
they grow, the plans, and the views' topics of every frame; read back with the MCAP reader."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from _support import import_or_skip

import_or_skip("foxglove", "foxglove-sdk (the [viz] extra) is not installed")
reader_mod = import_or_skip("mcap.reader", "the mcap reader is not installed")
decoder_mod = import_or_skip("mcap_protobuf.decoder", "mcap-protobuf-support is not installed")

from htetro.coverage import cli as cover_cli  # noqa: E402
from htetro.coverage.mapfile import FREE, crop_to_free, load_map, save_map  # noqa: E402
from htetro.coverage.maps import WALL_M, _Canvas  # noqa: E402
from htetro.coverage.record import COVERED_TOPIC, MAP_TOPIC, PLAN_TOPIC  # noqa: E402
from htetro.viz import topics  # noqa: E402

W = WALL_M


def _read(path: Path) -> tuple[dict[str, list[Any]], dict[str, str]]:
    decoders = decoder_mod.DecoderFactory()
    out: dict[str, list[Any]] = defaultdict(list)
    schemas: dict[str, str] = {}
    with path.open("rb") as f:
        reader = reader_mod.make_reader(f)
        for schema, channel, msg in reader.iter_messages(log_time_order=True):
            schemas[channel.topic] = schema.name
            if channel.message_encoding == "json":
                out[channel.topic].append(json.loads(msg.data))
            else:
                out[channel.topic].append(decoders.decoder_for(channel.message_encoding, schema)(msg.data))
    return out, schemas


def test_cover_records_the_map_the_covered_cells_and_the_plan(tmp_path: Path) -> None:
    c = _Canvas(1.5 + 2 * W, 1.2 + 2 * W)
    c.free(W, W, W + 1.5, W + 1.2)
    c.block(W + 0.9, W + 0.9, W + 1.0, W + 1.0)
    yaml = save_map(tmp_path / "small.yaml", c.grid, 0.05)
    out = tmp_path / "out"
    mcap = tmp_path / "run.mcap"
    rc = cover_cli.main(["--map", str(yaml), "--start", f"{W + 0.3},{W + 0.3},0", "--out", str(out),
                         "--shapes", "I", "--seed", "4", "--mcap", str(mcap)])
    rep = json.loads((out / "report.json").read_text())
    assert rc == 0, rep.get("error")
    msgs, schemas = _read(mcap)
    assert schemas[MAP_TOPIC] == "foxglove.Grid" and schemas[COVERED_TOPIC] == "foxglove.Grid"
    assert schemas[PLAN_TOPIC] == "foxglove.PosesInFrame"
    occ = crop_to_free(load_map(yaml))  # what the run works on
    grid = msgs[MAP_TOPIC][0]
    assert grid.column_count == occ.width and grid.row_stride == occ.width
    cells = np.frombuffer(grid.data, dtype=np.uint8).reshape(occ.height, occ.width)
    assert ((cells == 0) == (occ.state == FREE)).all() and (cells[occ.state != FREE] == 100).all()
    assert abs(grid.cell_size.x - 0.05) < 1e-9
    grown = [int((np.frombuffer(g.data, dtype=np.uint8) == 1).sum()) for g in msgs[COVERED_TOPIC]]
    assert len(grown) >= 5 and grown == sorted(grown) and grown[0] < grown[-1]
    assert grown[-1] >= 0.8 * int(occ.free.sum())  # the last grid: what the robot believes it covered
    assert len(msgs[PLAN_TOPIC]) == 1 + rep["replans"] and len(msgs[PLAN_TOPIC][0].poses) > 5
    frames = len(msgs[topics.STATE_TOPIC])
    assert frames > 100 and len(msgs[topics.POSE_TOPIC]) == frames
