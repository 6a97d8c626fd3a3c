#!/usr/bin/env bash
# A short, bounded fuzz of the firmware's host link: run.sh FUZZ_BINARY [SECONDS]
# Seeds the corpus with the shared protocol vectors, so the fuzzer starts from valid frames.
set -euo pipefail
bin=$1
seconds=${2:-20}
here=$(cd "$(dirname "$0")" && pwd)
corpus=$(dirname "$bin")/fuzz_corpus
mkdir -p "$corpus"
python3 - "$here/../../protocol/vectors/frames.json" "$corpus" <<'PY'
import json, sys, pathlib
vectors = json.loads(pathlib.Path(sys.argv[1]).read_text())["vectors"]
out = pathlib.Path(sys.argv[2])
stream = b""
for v in vectors:
    frame = bytes.fromhex(v["frame"])
    (out / f"seed_{v['name']}").write_bytes(frame)
    stream += frame
(out / "seed_all").write_bytes(stream)
PY
exec "$bin" -max_total_time="$seconds" -max_len=1024 -print_final_stats=1 "$corpus"
