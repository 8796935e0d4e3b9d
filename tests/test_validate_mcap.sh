#!/usr/bin/env bash
# Self-test of tests/validate_mcap.py: writes small MCAP files with the PyPI mcap writer (the
# vendored Foxglove schemas and quadsim's own), then checks the validator's verdicts:
#   - valid files, chunks compressed with zstd, lz4 and none      -> exit 0
#   - --expect-topic with the right / a wrong count               -> exit 0 / 1
#   - schema violations, a non-json channel, a NaN token          -> exit 1
#   - a file cut in the middle of a chunk (killed writer):
#       with --allow-unfinished -> exit 0 and the count of messages in the flushed chunks
#       without                 -> exit 1 with a clear "unfinished" message
#
# Usage: tests/test_validate_mcap.sh     (PYTHON=... to choose the interpreter)
# If the interpreter lacks the pinned packages, they are installed into a venv in the temp dir
# from tests/requirements.txt (PyPI).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/.." && pwd)"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

py="${PYTHON:-python3}"
if ! "$py" -c 'import mcap, jsonschema, lz4, zstandard' 2>/dev/null; then
    echo "installing tests/requirements.txt into a temporary venv"
    "$py" -m venv "$tmp/venv"
    "$tmp/venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$here/requirements.txt"
    py="$tmp/venv/bin/python"
fi

# ------------------------------------------------------------------------------------------
# Generator: gen.py SCHEMA_DIR OUT_DIR
cat >"$tmp/gen.py" <<'PYEOF'
import json, math, os, sys
from mcap.writer import CompressionType, Writer

schema_dir, out = sys.argv[1], sys.argv[2]

def load(rel):
    with open(os.path.join(schema_dir, rel), "rb") as f:
        return f.read()

def stamp(t):
    ns = int(round(t * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}

def quat_zyx(phi, theta, psi):
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return {"x": sr * cp * cy - cr * sp * sy, "y": cr * sp * cy + sr * cp * sy,
            "z": cr * cp * sy - sr * sp * cy, "w": cr * cp * cy + sr * sp * sy}

IDENT = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}

def entity(t, eid, **prims):
    e = {"timestamp": stamp(t), "frame_id": "world", "id": eid, "lifetime": {"sec": 0, "nsec": 0},
         "frame_locked": False, "metadata": [], "arrows": [], "cubes": [], "spheres": [],
         "cylinders": [], "lines": [], "triangles": [], "texts": [], "models": []}
    e.update(prims)
    return e

def state(k):
    t = k * 1e-3
    return {"seq": k, "t": t,
            "position": {"x": 0.5 * t, "y": 4.25 * math.sin(2 * math.pi * 0.12525 * 0.5 * t), "z": min(t, 1.0)},
            "velocity": {"x": 0.5, "y": 0.1, "z": 0.0},
            "euler": {"phi": 0.01, "theta": -0.02, "psi": 0.0},
            "body_rates": {"p": 0.0, "q": 0.0, "r": 0.0},
            "rotor_speeds": [519.6, 519.6, 519.6, 519.6]}

def reference(k):
    t = k * 1e-3
    v3 = lambda x, y, z: {"x": x, "y": y, "z": z}
    return {"seq": k, "t": t, "position": v3(0.5 * t, 0.0, 1.0), "velocity": v3(0.5, 0.0, 0.0),
            "acceleration": v3(0, 0, 0), "jerk": v3(0, 0, 0), "snap": v3(0, 0, 0),
            "psi": 0.0, "psi_dot": 0.0, "psi_ddot": 0.0}

COMMAND = {"seq": 3, "t": 0.003, "u1": 10.8, "u2": 0.0, "u3": -0.1, "u4": 0.0,
           "saturation": 0b1001, "saturation_flags": ["thrust_min", "cosine_guard"],
           "lyapunov": {"z": 0.5, "x": 0.01, "y": 0.02, "psi": 0.0},
           "reference": {"x": 0.0015, "y": 0.0, "z": 1.0, "psi": 0.0}, "applied": True}
ERROR = {"seq": 3, "t": 0.003, "x": 0.001, "y": -0.002, "z": -0.5, "psi": 0.0}
CYCLES = [
    {"seq": 1, "t": 0.001, "round_trip_us": 84.5, "wake_jitter_us": 12.25, "deadline_slack_us": 900.0,
     "outcome": "on_time", "host_stalls": 0, "loop_misses": 0, "slips": 0},
    {"seq": 2, "t": 0.002,
     "outcome": "held", "host_stalls": 1, "loop_misses": 1, "slips": 0},
]
GAP = {"topic": "/quadsim/reference", "t": 0.01, "expected_seq": 10, "received_seq": 13, "missing": 3}
M = lambda v, s: {"value": v, "sigma": s}
SCENE = {"w_f": M(1.2, 0.01), "w_s1": M(0.75, 0.01), "w_s2": M(0.52, 0.01), "t_t": M(2.72, 0.0106),
         "f_ref": M(0.12525, 0.000166), "amplitude": 4.25, "speed": 0.5, "altitude": 1.0,
         "trees": [{"index": 0, "centre": {"x": 2.0, "y": 0.0}, "size": {"x": 0.75, "y": 1.2}},
                   {"index": 1, "centre": {"x": 6.0, "y": 0.0}, "size": {"x": 0.52, "y": 1.2}}]}
RUN = {"mode": "lockstep", "prefix": "runs/selftest", "contract_version": 1,
       "scenario": {"duration": 40.0, "planner": {"amplitude": 4.25}}}

def trees_update(t):
    cyl = lambda tr: {"pose": {"position": {"x": tr["centre"]["x"], "y": tr["centre"]["y"], "z": 2.5},
                               "orientation": IDENT},
                      "size": {"x": tr["size"]["x"], "y": tr["size"]["y"], "z": 5.0},
                      "bottom_scale": 1.0, "top_scale": 1.0,
                      "color": {"r": 0.1, "g": 0.6, "b": 0.2, "a": 0.9}}
    return {"deletions": [], "entities": [entity(t, "trees", cylinders=[cyl(tr) for tr in SCENE["trees"]])]}

def path_update(t):
    pts = [{"x": 0.1 * i, "y": 4.25 * math.sin(2 * math.pi * 0.12525 * 0.1 * i), "z": 1.0} for i in range(100)]
    line = {"type": 0, "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": IDENT},
            "thickness": 0.05, "scale_invariant": False, "points": pts,
            "color": {"r": 1.0, "g": 0.5, "b": 0.0, "a": 1.0}, "colors": [], "indices": []}
    return {"deletions": [], "entities": [entity(t, "reference_path", lines=[line])]}

def tf(k):
    s = state(k)
    e = s["euler"]
    return {"timestamp": stamp(s["t"]), "parent_frame_id": "world", "child_frame_id": "body",
            "translation": s["position"], "rotation": quat_zyx(e["phi"], e["theta"], e["psi"])}

class Log:
    def __init__(self, path, compression=CompressionType.ZSTD, chunk_size=2048):
        self.f = open(path, "wb")
        self.w = Writer(self.f, chunk_size=chunk_size, compression=compression)
        self.w.start(profile="", library="quadsim-selftest")
        self.channels, self.schemas, self.n = {}, {}, 0

    def schema(self, name, data, encoding="jsonschema"):
        if name not in self.schemas:
            self.schemas[name] = self.w.register_schema(name=name, encoding=encoding, data=data)
        return self.schemas[name]

    def channel(self, topic, schema_name, schema_file, message_encoding="json"):
        if topic not in self.channels:
            sid = self.schema(schema_name, load(schema_file))
            self.channels[topic] = self.w.register_channel(topic=topic, message_encoding=message_encoding, schema_id=sid)
        return self.channels[topic]

    def log(self, topic, schema_name, schema_file, msg, t, raw=None):
        cid = self.channel(topic, schema_name, schema_file)
        ns = int(round(t * 1e9))
        data = raw if raw is not None else json.dumps(msg, separators=(",", ":")).encode()
        self.w.add_message(channel_id=cid, log_time=ns, publish_time=ns, data=data, sequence=self.n)
        self.n += 1

    def close(self):
        self.w.finish()
        self.f.close()

FT = ("foxglove.FrameTransform", "foxglove/FrameTransform.json")
SU = ("foxglove.SceneUpdate", "foxglove/SceneUpdate.json")
Q = lambda name: ("quadsim." + name, "quadsim/%s.json" % name)

def good(path, compression):
    log = Log(path, compression)
    log.log("/quadsim/run", *Q("RunInfo"), RUN, 0.0)
    log.log("/quadsim/scene", *Q("Scene"), SCENE, 0.0)
    log.log("/scene/trees", *SU, trees_update(0.0), 0.0)
    log.log("/scene/path", *SU, path_update(0.0), 0.0)
    for k in range(60):
        t = k * 1e-3
        log.log("/quadsim/reference", *Q("ReferenceSample"), reference(k), t)
        log.log("/quadsim/state", *Q("VehicleState"), state(k), t)
        log.log("/tf", *FT, tf(k), t)
        if k == 3:
            log.log("/quadsim/command", *Q("ActuatorCommand"), COMMAND, t)
            log.log("/quadsim/error", *Q("TrackingError"), ERROR, t)
        if k in (1, 2):
            log.log("/quadsim/cycle", *Q("Cycle"), CYCLES[k - 1], t)
        if k == 10:
            log.log("/quadsim/gap", *Q("Gap"), GAP, t)
    log.close()
    return log.n

n = good(os.path.join(out, "good_zstd.mcap"), CompressionType.ZSTD)
good(os.path.join(out, "good_lz4.mcap"), CompressionType.LZ4)
good(os.path.join(out, "good_none.mcap"), CompressionType.NONE)
with open(os.path.join(out, "good.count"), "w") as f:
    f.write(str(n))

# Every schema but quadsim.Cycle.
log = Log(os.path.join(out, "lint_clean.mcap"))
log.log("/quadsim/run", *Q("RunInfo"), RUN, 0.0)
log.log("/quadsim/scene", *Q("Scene"), SCENE, 0.0)
log.log("/scene/trees", *SU, trees_update(0.0), 0.0)
log.log("/scene/path", *SU, path_update(0.0), 0.0)
log.log("/quadsim/reference", *Q("ReferenceSample"), reference(0), 0.0)
log.log("/quadsim/state", *Q("VehicleState"), state(0), 0.0)
log.log("/tf", *FT, tf(0), 0.0)
log.log("/quadsim/command", *Q("ActuatorCommand"), COMMAND, 0.0)
log.log("/quadsim/error", *Q("TrackingError"), ERROR, 0.0)
log.log("/quadsim/gap", *Q("Gap"), GAP, 0.0)
log.close()

# Schema violations: missing field, extra field, wrong array length, wrong enum, wrong line type.
log = Log(os.path.join(out, "bad_schema.mcap"))
s = state(0); del s["velocity"]
log.log("/quadsim/state", *Q("VehicleState"), s, 0.0)
s = state(1); s["extra"] = 1
log.log("/quadsim/state", *Q("VehicleState"), s, 0.001)
s = state(2); s["rotor_speeds"] = [1.0, 2.0, 3.0]
log.log("/quadsim/state", *Q("VehicleState"), s, 0.002)
c = dict(CYCLES[0]); c["outcome"] = "late"
log.log("/quadsim/cycle", *Q("Cycle"), c, 0.001)
u = path_update(0.0); u["entities"][0]["lines"][0]["type"] = 7
log.log("/scene/path", *SU, u, 0.0)
log.close()

# A channel that is not json.
log = Log(os.path.join(out, "bad_encoding.mcap"))
sid = log.schema("quadsim.TrackingError", load("quadsim/TrackingError.json"))
cid = log.w.register_channel(topic="/quadsim/error", message_encoding="cbor", schema_id=sid)
log.w.add_message(channel_id=cid, log_time=0, publish_time=0, data=b"\xa0", sequence=0)
log.close()

# NaN is not JSON (serde_json would write null; Python's json would write NaN).
log = Log(os.path.join(out, "nan.mcap"))
raw = json.dumps(ERROR).replace("0.001", "NaN").encode()
log.log("/quadsim/error", *Q("TrackingError"), None, 0.0, raw=raw)
log.close()
PYEOF

# Cutter: cut.py IN OUT -> prints "CUT_OFFSET EXPECTED_MESSAGES": cuts IN in the middle of its
# middle chunk; the expected count is the number of messages in the chunks before it, read
# from the complete file (independent of the validator's own framing scan).
cat >"$tmp/cut.py" <<'PYEOF'
import sys
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
src, dst = sys.argv[1], sys.argv[2]
with open(src, "rb") as f:
    chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
assert len(chunks) >= 4, len(chunks)
with open(src, "rb") as f:
    records = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
k = len(chunks) // 2  # cut inside chunk k; chunks 0..k-1 were flushed whole
expected = sum(isinstance(r, Message) for c in records[:k] for r in breakup_chunk(c))
cut = chunks[k].chunk_start_offset + chunks[k].chunk_length // 2
with open(src, "rb") as f:
    data = f.read(cut)
with open(dst, "wb") as f:
    f.write(data)
# The same cut as a streaming writer (mcap-rust) leaves it: the open chunk's length is still the
# u64::MAX placeholder.
with open(dst.replace(".mcap", "_inprogress.mcap"), "wb") as f:
    f.write(data[: chunks[k].chunk_start_offset + 1] + b"\xff" * 8 + data[chunks[k].chunk_start_offset + 9 :])
print(cut, expected)
PYEOF

"$py" "$tmp/gen.py" "$root/flightlog/schemas" "$tmp"
total="$(cat "$tmp/good.count")"
read -r cut_at cut_expected < <("$py" "$tmp/cut.py" "$tmp/good_zstd.mcap" "$tmp/truncated.mcap")
echo "generated: $total messages per good file; truncated copy cut at byte $cut_at (expect $cut_expected messages)"

# ------------------------------------------------------------------------------------------
passed=0
failed=0
# check NAME WANT_STATUS GREP_PATTERN -- validator args...
check() {
    local name="$1" want="$2" pattern="$3"
    shift 4
    local status=0
    "$py" "$here/validate_mcap.py" "$@" >"$tmp/out.txt" 2>&1 || status=$?
    if [[ "$status" == "$want" ]] && grep -Eq -- "$pattern" "$tmp/out.txt"; then
        echo "ok   $name (exit $status)"
        passed=$((passed + 1))
    else
        echo "FAIL $name: exit $status (want $want), output must match /$pattern/:"
        sed 's/^/     | /' "$tmp/out.txt"
        failed=$((failed + 1))
    fi
}

check "valid, zstd chunks" 0 "PASS good_zstd.mcap: $total message" -- "$tmp/good_zstd.mcap"
check "valid, lz4 chunks" 0 "PASS good_lz4.mcap: $total message" -- "$tmp/good_lz4.mcap"
check "valid, uncompressed chunks" 0 "PASS good_none.mcap" -- "$tmp/good_none.mcap"
check "per-topic summary line" 0 "/quadsim/state +60  quadsim.VehicleState  ok" -- "$tmp/good_zstd.mcap"
check "every schema passes the Foxglove lint" 0 "^PASS good_zstd.mcap" -- "$tmp/good_zstd.mcap" --foxglove-lint error
check "all other schemas pass the Foxglove lint" 0 "^PASS lint_clean.mcap" -- "$tmp/lint_clean.mcap" --foxglove-lint error
check "--expect-topic, right counts" 0 "^PASS" -- "$tmp/good_lz4.mcap" \
    --expect-topic /quadsim/state:60 --expect-topic /tf:60 --expect-topic /quadsim/cycle:2
check "--expect-topic, wrong count" 1 "expect-topic /quadsim/state: expected 61 message\(s\), found 60" -- \
    "$tmp/good_lz4.mcap" --expect-topic /quadsim/state:61
check "--expect-topic, absent topic" 1 "expected 1 message\(s\), found 0" -- \
    "$tmp/good_lz4.mcap" --expect-topic /nope:1
check "schema violations" 1 "/quadsim/state log_time 0 .*'velocity' is a required property" -- "$tmp/bad_schema.mcap"
check "schema violation: extra field" 1 "Additional properties are not allowed \('extra'" -- "$tmp/bad_schema.mcap"
check "schema violation: rotor_speeds length" 1 "rotor_speeds: \[1.0, 2.0, 3.0\] is too short" -- "$tmp/bad_schema.mcap"
check "schema violation: enum" 1 "\\\$.outcome: 'late' is not one of" -- "$tmp/bad_schema.mcap"
check "schema violation: Foxglove line type" 1 "/scene/path .*lines\[0\].type" -- "$tmp/bad_schema.mcap"
check "non-json channel" 1 "message_encoding is 'cbor', expected 'json'" -- "$tmp/bad_encoding.mcap"
check "NaN token" 1 "non-standard JSON token NaN" -- "$tmp/nan.mcap"
check "truncated, --allow-unfinished" 0 "PASS truncated.mcap: $cut_expected message\(s\) read" -- \
    "$tmp/truncated.mcap" --allow-unfinished
check "truncated, --allow-unfinished reports the cut" 0 "Chunk record at byte [0-9]+ cut" -- \
    "$tmp/truncated.mcap" --allow-unfinished
check "truncated, --allow-unfinished + exact count" 0 "^PASS" -- "$tmp/truncated.mcap" --allow-unfinished \
    --expect-topic /quadsim/run:1
check "in-progress chunk (placeholder length), --allow-unfinished" 0 \
    "PASS truncated_inprogress.mcap: $cut_expected message" -- "$tmp/truncated_inprogress.mcap" --allow-unfinished
check "in-progress chunk is reported as such" 0 "Chunk record at byte [0-9]+ was still being written" -- \
    "$tmp/truncated_inprogress.mcap" --allow-unfinished
check "truncated, strict" 1 "ERROR file is unfinished: .*Re-run with --allow-unfinished" -- "$tmp/truncated.mcap"
head -c 5 "$tmp/good_zstd.mcap" >"$tmp/stub.mcap"
check "not MCAP" 1 "not an MCAP file" -- "$tmp/stub.mcap"
check "missing file" 1 "no such file" -- "$tmp/does-not-exist.mcap"

echo "$passed passed, $failed failed"
[[ "$failed" == 0 ]]
