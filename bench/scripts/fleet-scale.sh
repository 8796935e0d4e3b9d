#!/usr/bin/env bash
# Fleet scale: for each fleet size N, a real-time run of DURATION seconds through ./launch.sh
# (recorder on) with cyclictest measuring the machine's own 1 kHz wake-up latency alongside,
# then a lockstep run without recorder for the vehicle-steps/s. Writes OUT/table.csv,
# OUT/report.md (misses by kind, round trip p50/p99/max, plant and controller compute per tick,
# CPU use and peak RSS of each process, log loss, cyclictest) and OUT/fleet-scale.png (round
# trip p99 and misses against N).
#   bench/scripts/fleet-scale.sh [DURATION] [OUT] [extra launch.sh options...]
# NS="1 10 100 1000 2000" sets the fleet sizes (default), LOCKSTEP=0 skips the lockstep runs.
set -euo pipefail
cd "$(dirname "$0")/../.."
usage() { sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//'; }
case "${1:-}" in -h | --help) usage; exit 0 ;; esac
duration=${1:-60}
out=${2:-runs/fleet-scale-$(date +%Y%m%d-%H%M%S)}
shift $(($# >= 2 ? 2 : $#))
ns=${NS:-1 10 100 1000 2000}
lockstep=${LOCKSTEP:-1}
if ! [[ $duration =~ ^[0-9]+$ ]] || [ "$duration" -lt 5 ]; then
  echo "fleet-scale: DURATION '$duration' must be a whole number of seconds >= 5" >&2
  exit 2
fi
for n in $ns; do
  [[ $n =~ ^[0-9]+$ ]] && [ "$n" -ge 1 ] && [ "$n" -le 4096 ] || {
    echo "fleet-scale: NS has '$n'; give fleet sizes from 1 to 4096" >&2
    exit 2
  }
done
command -v cyclictest >/dev/null || { echo "fleet-scale: cyclictest missing: apt-get install rt-tests" >&2; exit 1; }
mkdir -p "$out"
cargo build --release --locked --bins -q

for n in $ns; do
  echo "fleet-scale: N = $n, real time ${duration} s ($(date +%H:%M:%S)) ..." >&2
  mkdir -p "$out/n$n"
  cyclictest -m -t2 -a 0,1 -p 80 -i 1000 -D "$((duration + 2))" -q -h 1000 >"$out/n$n/cyclictest.txt" 2>&1 &
  ct=$!
  # Exit status 3 (a log lost samples) and 1 (a process failed, e.g. the fleet is too large)
  # are findings for the table, not failures of the benchmark.
  rc=0
  ./launch.sh --no-build --no-trajectory --vehicles "$n" --duration "$duration" --out "$out/n$n/rt" "$@" \
    >"$out/n$n/rt.txt" 2>&1 || rc=$?
  echo "$rc" >"$out/n$n/rt.status"
  wait "$ct" || true
  if [ "$lockstep" = 1 ]; then
    # About 20 million vehicle-steps, between 2 and 40 s of simulated time.
    ls_duration=$(python3 -c "print(max(2, min(40, round(20000 / $n))))")
    echo "fleet-scale: N = $n, lockstep ${ls_duration} s ..." >&2
    rc=0
    ./launch.sh --no-build --lockstep --no-record --no-trajectory --vehicles "$n" --duration "$ls_duration" \
      --out "$out/n$n/lockstep" >"$out/n$n/lockstep.txt" 2>&1 || rc=$?
    echo "$rc" >"$out/n$n/lockstep.status"
  fi
done

python3 - "$out" "$duration" "$ns" "$*" <<'PY'
import json, re, sys, os, platform, datetime
out, duration, ns, extra = sys.argv[1], int(sys.argv[2]), sys.argv[3].split(), sys.argv[4]

def load(path):
    try:
        return json.load(open(path))
    except (OSError, ValueError):
        return None

def cyclic(path):
    try:
        ct = open(path).read()
        mx = [int(x) for x in re.search(r"# Max Latencies: (.*)", ct).group(1).split()]
        return max(mx)
    except (OSError, AttributeError, ValueError):
        return None

def h(report, name, key):
    try:
        return report["histograms"][name][key]
    except (KeyError, TypeError):
        return None

rows = []
for n in ns:
    d = f"{out}/n{n}"
    rt = f"{d}/rt"
    plant, ctrl, rec, summ = (load(f"{rt}/{x}.json") for x in ("plant", "controller", "recorder", "summary"))
    lock = load(f"{d}/lockstep/plant.json")
    status = open(f"{d}/rt.status").read().strip() if os.path.exists(f"{d}/rt.status") else "?"
    row = {"N": int(n), "rt_status": status}
    if plant:
        dl = plant["deadlines"]
        row.update({
            "ticks": plant["ticks"], "misses": plant["misses"], "loop_misses": dl["loop_misses"],
            "host_stalls": dl["host_stalls"], "controller_late_wakes": dl["controller_late_wakes"],
            "controller_descheduled": dl["controller_descheduled"], "unanswered": dl["unanswered"],
            "controller_absent": dl["controller_absent"], "late_commands": dl["late_commands"],
            "rtt_p50_us": h(plant, "round_trip", "p50_us"), "rtt_p99_us": h(plant, "round_trip", "p99_us"),
            "rtt_max_us": h(plant, "round_trip", "max_us"),
            "plant_compute_p50_us": h(plant, "plant_compute", "p50_us"),
            "plant_compute_p99_us": h(plant, "plant_compute", "p99_us"),
            "records_dropped": plant["records_dropped"],
        })
    if ctrl:
        row.update({
            "controller_compute_p50_us": h(ctrl, "controller_compute", "p50_us"),
            "controller_compute_p99_us": h(ctrl, "controller_compute", "p99_us"),
        })
    for name, r in (("plant", plant), ("controller", ctrl), ("recorder", rec)):
        if r:
            wall = duration
            row[f"{name}_cpu_pct"] = round(100.0 * (r.get("cpu_user_s", 0) + r.get("cpu_system_s", 0)) / wall, 1)
            row[f"{name}_peak_rss_mib"] = round(r["peak_rss_bytes"] / 2**20, 1) if r.get("peak_rss_bytes") else None
    if summ:
        row["log_loss"] = summ.get("log_loss", {}).get("total")
    row["cyclictest_max_us"] = cyclic(f"{d}/cyclictest.txt")
    if lock and lock.get("wall_time_s"):
        row["lockstep_vehicle_steps_per_s"] = round(lock["ticks"] * int(n) / lock["wall_time_s"])
        row["lockstep_peak_rss_mib"] = round(lock["peak_rss_bytes"] / 2**20, 1)
    rows.append(row)

cols = ["N", "rt_status", "ticks", "misses", "loop_misses", "host_stalls", "controller_late_wakes",
        "controller_descheduled", "unanswered", "controller_absent", "late_commands",
        "rtt_p50_us", "rtt_p99_us", "rtt_max_us", "plant_compute_p50_us", "plant_compute_p99_us",
        "controller_compute_p50_us", "controller_compute_p99_us", "plant_cpu_pct",
        "controller_cpu_pct", "recorder_cpu_pct", "plant_peak_rss_mib", "controller_peak_rss_mib",
        "recorder_peak_rss_mib", "records_dropped", "log_loss", "cyclictest_max_us",
        "lockstep_vehicle_steps_per_s", "lockstep_peak_rss_mib"]
with open(f"{out}/table.csv", "w") as f:
    f.write(",".join(cols) + "\n")
    for r in rows:
        f.write(",".join("" if r.get(c) is None else str(r.get(c)) for c in cols) + "\n")

def fmt(v):
    return "-" if v is None else (f"{v:.1f}" if isinstance(v, float) else str(v))

with open(f"{out}/report.md", "w") as f:
    f.write(f"# Fleet scale, {datetime.date.today()}\n\n")
    f.write(f"Command: `bench/scripts/fleet-scale.sh {duration} {out} {extra}` (NS=\"{' '.join(ns)}\"); "
            f"machine: {platform.node()}, {os.cpu_count()} CPUs, Linux {platform.release()}.\n")
    f.write(f"Each N: {duration} s in real time through launch.sh (recorder on) with cyclictest alongside, "
            "then lockstep without recorder. rt status: launch.sh's exit status (0 ok, 1 a process failed, 3 a log lost samples).\n\n")
    f.write("| N | rt status | misses (loop / host / late wake / desched / unanswered / absent) | round trip p50 / p99 / max us | plant compute p50 / p99 us | controller compute p50 / p99 us | CPU % plant / ctrl / rec | peak RSS MiB plant / ctrl / rec | log loss | cyclictest max us | lockstep vehicle-steps/s |\n")
    f.write("|---|---|---|---|---|---|---|---|---|---|---|\n")
    for r in rows:
        f.write(f"| {r['N']} | {r['rt_status']} | {fmt(r.get('misses'))} ({fmt(r.get('loop_misses'))} / {fmt(r.get('host_stalls'))} / "
                f"{fmt(r.get('controller_late_wakes'))} / {fmt(r.get('controller_descheduled'))} / {fmt(r.get('unanswered'))} / {fmt(r.get('controller_absent'))}) | "
                f"{fmt(r.get('rtt_p50_us'))} / {fmt(r.get('rtt_p99_us'))} / {fmt(r.get('rtt_max_us'))} | "
                f"{fmt(r.get('plant_compute_p50_us'))} / {fmt(r.get('plant_compute_p99_us'))} | "
                f"{fmt(r.get('controller_compute_p50_us'))} / {fmt(r.get('controller_compute_p99_us'))} | "
                f"{fmt(r.get('plant_cpu_pct'))} / {fmt(r.get('controller_cpu_pct'))} / {fmt(r.get('recorder_cpu_pct'))} | "
                f"{fmt(r.get('plant_peak_rss_mib'))} / {fmt(r.get('controller_peak_rss_mib'))} / {fmt(r.get('recorder_peak_rss_mib'))} | "
                f"{fmt(r.get('log_loss'))} | {fmt(r.get('cyclictest_max_us'))} | {fmt(r.get('lockstep_vehicle_steps_per_s'))} |\n")
print(open(f"{out}/report.md").read())
PY
"${CARGO_TARGET_DIR:-target}/release/quadsim" log scale-plot --csv "$out/table.csv" --out "$out/fleet-scale.png"
echo "fleet-scale: $out/report.md, $out/table.csv, $out/fleet-scale.png" >&2
