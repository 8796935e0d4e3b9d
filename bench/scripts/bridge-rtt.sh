#!/usr/bin/env bash
# Bridge round trip: in two fresh network namespaces joined by a veth pair (10.77.0.1 and
# 10.77.0.2, removed at the end), DURATION seconds (default 60) of each, back to back:
#   1. the same-host loop over iceoryx2 (./launch.sh in namespace A),
#   2. the loop with the controller in namespace B, through two quadsim-bridge over Zenoh,
#   3. raw Zenoh ping-pong of the same payloads (one state out, one command back, every 1 ms)
#      with the bridge's Zenoh settings (quadsim-zenoh-pingpong).
# Prints the round trips (p50 / p99 / p99.9 / max) and the misses; writes OUT/report.md.
# --low-latency among the extra options: Zenoh's low-latency transport in the bridges and in
# the ping-pong (quadsim-bridge --low-latency).
# Takes the machine's real-time lock (QUADSIM_RT_LOCK, else target/realtime-tests.lock).
#   bench/scripts/bridge-rtt.sh [DURATION] [OUT] [extra launch.sh options...]
set -euo pipefail
cd "$(dirname "$0")/../.."
usage() { sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'; }
case "${1:-}" in -h | --help) usage; exit 0 ;; esac
duration=${1:-60}
out=${2:-runs/bridge-rtt-$(date +%Y%m%d-%H%M%S)}
shift $(($# >= 2 ? 2 : $#))
extra=() zenoh=() bridged=()
for arg in "$@"; do
  if [ "$arg" = --low-latency ]; then
    zenoh=(--low-latency)
    bridged=(--bridge-arg --low-latency --remote-bridge-arg --low-latency)
  else
    extra+=("$arg")
  fi
done
set -- "${extra[@]}"
if ! [[ $duration =~ ^[0-9]+$ ]] || [ "$duration" -lt 5 ]; then
  echo "bridge-rtt: DURATION '$duration' must be a whole number of seconds >= 5" >&2
  exit 2
fi
[ "$(id -u)" = 0 ] || { echo "bridge-rtt: needs root (ip netns)" >&2; exit 1; }
mkdir -p "$out"
out=$(cd "$out" && pwd)
cargo build --release --locked --bins -q
lock=${QUADSIM_RT_LOCK:-target/realtime-tests.lock}
exec 9>"$lock"
flock 9
a=qbrttA$$ b=qbrttB$$ va=qra$$ vb=qrb$$
cleanup() { ip netns del "$a" 2>/dev/null || true; ip netns del "$b" 2>/dev/null || true; }
trap cleanup EXIT
ip netns add "$a"
ip netns add "$b"
ip link add "$va" type veth peer name "$vb"
ip link set "$va" netns "$a"
ip link set "$vb" netns "$b"
ip -n "$a" addr add 10.77.0.1/24 dev "$va"
ip -n "$b" addr add 10.77.0.2/24 dev "$vb"
for x in "$a:$va" "$b:$vb"; do
  ip -n "${x%%:*}" link set "${x#*:}" up
  ip -n "${x%%:*}" link set lo up
done
bin=target/release
echo "bridge-rtt: 1/3 same-host iceoryx2 loop, $duration s" >&2
ip netns exec "$a" ./launch.sh --no-build --no-record --duration "$duration" --out "$out/local" --prefix "brtl$$_" "$@" >/dev/null || true
echo "bridge-rtt: 2/3 controller in the other namespace through the bridge, $duration s" >&2
ip netns exec "$a" ./launch.sh --no-build --no-record --duration "$duration" --out "$out/bridged" --prefix "brta$$_" \
  --remote-controller "ip netns exec $b" --remote-prefix "brtb$$_" \
  --bridge-listen tcp/10.77.0.1:7447 --bridge-connect tcp/10.77.0.1:7447 "${bridged[@]}" "$@" >/dev/null || true
echo "bridge-rtt: 3/3 raw Zenoh ping-pong, $duration s" >&2
ip netns exec "$b" "$bin/quadsim-zenoh-pingpong" pong --connect tcp/10.77.0.1:7448 --core 1 --fifo 80 "${zenoh[@]}" &
pong=$!
ip netns exec "$a" "$bin/quadsim-zenoh-pingpong" ping --listen tcp/10.77.0.1:7448 --core 1 --fifo 80 "${zenoh[@]}" \
  --seconds "$duration" --json "$out/zenoh.json" >/dev/null
kill "$pong" 2>/dev/null || true
wait "$pong" 2>/dev/null || true
python3 - "$out" "$duration" <<'PY'
import json, sys, os
out, duration = sys.argv[1], sys.argv[2]
def load(p):
    try:
        return json.load(open(p))
    except (OSError, ValueError):
        return None
rows = []
for name, path in [("same-host iceoryx2 loop", "local/plant.json"), ("through the bridge (controller in namespace B)", "bridged/plant.json")]:
    p = load(os.path.join(out, path))
    if p is None:
        rows.append((name, None, "run failed"))
        continue
    d = p["deadlines"]
    rows.append((name, p["histograms"]["round_trip"], f'{p["misses"]} misses (link {d.get("link_misses", 0)}, loop {d["loop_misses"]}, host {d["host_stalls"]})'))
z = load(os.path.join(out, "zenoh.json"))
rows.append(("raw Zenoh ping-pong, same payloads", z["round_trip_us"] if z else None, f'{z["late_or_lost"]} late or lost of {z["sent"]}' if z else "failed"))
lines = [f"# Bridge round trip, {duration} s each ({os.uname().nodename})", "",
         "| loop | round trip p50 / p99 / p99.9 / max (us) | misses |", "|---|---|---|"]
for name, h, m in rows:
    q = "-" if h is None else f'{h["p50_us"]:.0f} / {h["p99_us"]:.0f} / {h["p99_9_us"]:.0f} / {h["max_us"]:.0f}'
    lines.append(f"| {name} | {q} | {m} |")
text = "\n".join(lines) + "\n"
open(os.path.join(out, "report.md"), "w").write(text)
print(text)
PY
