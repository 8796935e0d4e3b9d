#!/usr/bin/env bash
# Live view overhead (issue 17): real-time runs of DURATION seconds through ./launch.sh, in one
# sitting: without the live view, then with it and a client subscribed to every topic (the
# default decimation, as the Foxglove app would subscribe), then at full rate (--live-every 1).
# Prints a markdown table (round trip p50/p99/p99.9/max, misses by kind, recorder CPU, live
# messages sent and dropped, the load average before each run) and writes it to OUT/report.md.
#   bench/scripts/live-overhead.sh [DURATION] [OUT]
# Run it on a quiet machine (uptime load < 0.5); it takes the machine's real-time lock
# (QUADSIM_RT_LOCK, default target/realtime-tests.lock) around each run.
set -euo pipefail
cd "$(dirname "$0")/../.."
usage() { sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//'; }
case "${1:-}" in -h | --help) usage; exit 0 ;; esac
duration=${1:-120}
out=${2:-runs/live-overhead-$(date +%Y%m%d-%H%M%S)}
if ! [[ $duration =~ ^[0-9]+$ ]] || [ "$duration" -lt 8 ]; then
  echo "live-overhead: DURATION '$duration' must be a whole number of seconds >= 8" >&2
  exit 2
fi
lock=${QUADSIM_RT_LOCK:-target/realtime-tests.lock}
mkdir -p "$out" "$(dirname "$lock")"
cargo build --release --locked --bins -q
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')

run() { # NAME LAUNCH-OPTIONS...
  local name=$1
  shift
  echo "live-overhead: $name, ${duration} s ($(date +%H:%M:%S)) ..." >&2
  uptime >"$out/$name.load"
  local rc=0 client=""
  if [ "$#" -gt 0 ]; then
    # The client subscribes to everything for the flight's length (it connects while it starts).
    python3 tests/live_client.py watch --url "ws://127.0.0.1:$port" --topics all --count-only \
      --connect-wait 3600 --seconds "$((duration - 4))" >"$out/$name.client.json" 2>"$out/$name.client.err" &
    client=$!
  fi
  flock "$lock" ./launch.sh --no-build --duration "$duration" --out "$out/$name" --prefix "liveoh_${name}_" "$@" \
    >"$out/$name.txt" 2>&1 || rc=$?
  echo "$rc" >"$out/$name.status"
  [ -z "$client" ] || wait "$client" || echo "live-overhead: the client of $name failed (see $out/$name.client.err)" >&2
}

run without
run live-default --live "127.0.0.1:$port"
run live-full --live "127.0.0.1:$port" --live-every 1

python3 - "$out" "$duration" <<'PY' | tee "$out/report.md"
import json, os, sys
out, duration = sys.argv[1], int(sys.argv[2])
print(f"Live view overhead, {duration} s real-time runs, {os.uname().nodename}, same sitting\n")
print("| run | exit | load before | round trip p50 / p99 / p99.9 / max (us) | misses (loop, host stall, late wake, descheduled) | recorder CPU s | live sent / dropped | client states |")
print("|---|---|---|---|---|---|---|---|")
for name in ["without", "live-default", "live-full"]:
    d = os.path.join(out, name)
    try:
        s = json.load(open(os.path.join(d, "summary.json")))
        rec = json.load(open(os.path.join(d, "recorder.json")))
    except OSError as e:
        print(f"| {name} | - | - | missing: {e} | | | | |")
        continue
    rt = s["histograms_us"]["round_trip"]
    m = s["misses"]
    live = rec.get("live") or {}
    sent = sum(t["queued"] for t in (live.get("topics") or {}).values())
    client = "-"
    try:
        c = json.load(open(os.path.join(out, name + ".client.json")))
        st = c["sessions"][0]["topics"]["/quadsim/state"]
        client = f'{st["messages"]} ({st["rate_hz"]:.0f} Hz)'
    except (OSError, ValueError, KeyError, IndexError):
        pass
    load = open(os.path.join(out, name + ".load")).read().split("load average:")[-1].strip()
    status = open(os.path.join(out, name + ".status")).read().strip()
    print(f'| {name} | {status} | {load} | {rt["p50_us"]:.0f} / {rt["p99_us"]:.0f} / {rt["p99_9_us"]:.0f} / {rt["max_us"]:.0f} '
          f'| {m["total"]} ({m["loop"]}, {m["host_stall"]}, {m["controller_late_wake"]}, {m["controller_descheduled"]}) '
          f'| {s["cpu_s"]["recorder"]:.2f} | {sent if live else "-"} / {live.get("dropped", "-")} | {client} |')
PY
