#!/usr/bin/env python3
"""Generate the firmware header and the Python codec from protocol/htetro.json.

    python3 protocol/generate.py            # rewrite the generated files
    python3 protocol/generate.py --check    # exit 1 if a generated file is out of date

Outputs (committed): firmware/core/protocol_gen.h, host/htetro/_protocol.py and the reference part
of protocol/README.md. The work is split like pymavlink's: protogen/parse.py reads and validates the
definition, protogen/emit_cpp.py, emit_py.py and emit_md.py write the outputs; the runtimes they build
on are real files (firmware/core/protocol_runtime.h, host/htetro/_protocol_runtime.py).
The protocol hash is the CRC-32 (zlib) of the canonical JSON of the definition with every "doc" key
removed, so rewording a description keeps two builds compatible while any change to an id, a field, a
type, an enum value or the framing does not.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from protogen import emit_cpp, emit_md, emit_py
from protogen.parse import DefinitionError, load, protocol_hash, validate

__all__ = ["DefinitionError", "protocol_hash", "render", "validate"]

ROOT = Path(__file__).resolve().parent.parent
DEFINITION = ROOT / "protocol" / "htetro.json"
CPP_OUT = ROOT / "firmware" / "core" / "protocol_gen.h"
PY_OUT = ROOT / "host" / "htetro" / "_protocol.py"
README = ROOT / "protocol" / "README.md"


def render(definition_path: Path = DEFINITION) -> dict[Path, str]:
    definition = load(definition_path)
    h = protocol_hash(definition)
    return {
        CPP_OUT: emit_cpp.emit(definition, h),
        PY_OUT: emit_py.emit(definition, h),
        README: emit_md.emit(README.read_text(encoding="utf-8"), definition, h),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--check", action="store_true", help="fail if a generated file differs")
    ap.add_argument("--definition", type=Path, default=DEFINITION, help="the JSON definition to read")
    args = ap.parse_args(argv)
    try:
        outputs = render(args.definition)
    except DefinitionError as exc:
        print(f"generate.py: {exc}", file=sys.stderr)
        return 2
    stale = []
    for path, text in outputs.items():
        current = path.read_text(encoding="utf-8") if path.exists() else None
        if current == text:
            continue
        if args.check:
            stale.append(path.relative_to(ROOT))
        else:
            path.write_text(text, encoding="utf-8")
            print(f"generated {path.relative_to(ROOT)}")
    if stale:
        names = ", ".join(map(str, stale))
        print(f"out of date (run python3 protocol/generate.py): {names}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
