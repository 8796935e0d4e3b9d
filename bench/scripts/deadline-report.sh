#!/usr/bin/env bash
# Deadline report: runs the real-time loop through ./launch.sh for DURATION seconds with
# cyclictest (rt-tests) measuring the machine's own 1 kHz wake-up latency at the same time, and
# writes report.md next to the run's files.
#   bench/scripts/deadline-report.sh [DURATION] [OUT] [extra launch.sh options...]
# STRESS=1 runs `stress-ng --cpu 2` for the whole run. The report also gives the lockstep
# steps per second, each process's RSS and the loop threads' allocations per cycle.
set -euo pipefail
cd "$(dirname "$0")/../.."
duration=${1:-600}
out=${2:-runs/deadline-$(date +%Y%m%d-%H%M%S)}
shift $(( $# >= 2 ? 2 : $# ))
command -v cyclictest >/dev/null || { echo "deadline-report: cyclictest missing: apt-get install rt-tests" >&2; exit 1; }
mkdir -p "$out"
cargo build --release --locked --bins -q
if [ "${STRESS:-0}" = 1 ]; then
  command -v stress-ng >/dev/null || { echo "deadline-report: stress-ng missing: apt-get install stress-ng" >&2; exit 1; }
  stress-ng --cpu 2 --timeout "$((${duration%.*} + 5))s" --quiet &
fi
cyclictest -m -t2 -a 0,1 -p 80 -i 1000 -D "$((${duration%.*} + 2))" -q -h 1000 >"$out/cyclictest.txt" 2>&1 &
ct=$!
./launch.sh --no-build --duration "$duration" --out "$out/run" "$@" >"$out/launch.txt" 2>&1 || { cat "$out/launch.txt"; exit 1; }
wait "$ct"
./launch.sh --no-build --lockstep --no-record --out "$out/lockstep" >"$out/lockstep.txt" 2>&1
python3 - "$out" <<'PY'
import json, re, sys, platform, os, datetime
out = sys.argv[1]
s = json.load(open(f"{out}/run/summary.json"))
ct = open(f"{out}/cyclictest.txt").read()
total = [int(x) for x in re.search(r"# Total: (.*)", ct).group(1).split()]
over = [int(x) for x in re.search(r"# Histogram Overflows: (.*)", ct).group(1).split()]
mx = [int(x) for x in re.search(r"# Max Latencies: (.*)", ct).group(1).split()]
hist = {}
for line in ct.splitlines():
    if re.match(r"^\d{6}", line):
        parts = [int(x) for x in line.split()]
        hist[parts[0]] = parts[1:]
def pct(col, q):
    n = total[col]; acc = 0
    for us in sorted(hist):
        acc += hist[us][col]
        if acc >= q * n: return us
    return ">1000"
share = sum(over) / sum(total)
cyc = s["cycles"]; m = s["misses"]
lines = [f"# Deadline report, {datetime.date.today()}", "",
         f"Machine: {platform.node()}, {os.cpu_count()} CPUs, kernel {platform.release()}.",
         f"Command: `bench/scripts/deadline-report.sh {sys.argv[1:]}` (launch.sh real-time, cyclictest -m -t2 -a 0,1 -p 80 -i 1000 alongside).", "",
         "| hop (us) | p50 | p90 | p99 | p99.9 | p99.99 | max | count |", "|---|---|---|---|---|---|---|---|"]
for name, h in s["histograms_us"].items():
    lines.append(f"| {name} | {h['p50_us']:.1f} | {h['p90_us']:.1f} | {h['p99_us']:.1f} | {h['p99_9_us']:.1f} | {h['p99_99_us']:.1f} | {h['max_us']:.1f} | {h['count']} |")
lines += ["", "| cyclictest (us) | p50 | p99 | max | wake-ups | > 1 ms |", "|---|---|---|---|---|---|"]
for c in range(len(total)):
    lines.append(f"| CPU {c} | {pct(c,0.5)} | {pct(c,0.99)} | {mx[c]} | {total[c]} | {over[c]} ({100*over[c]/total[c]:.3f} %) |")
lines += ["", f"Cycles {cyc}; misses {m['total']} ({100*m['total']/cyc:.3f} %): host stall {m['host_stall']}, loop {m['loop']}; "
          f"plant slips {s['slips']} ({s['slipped_ms']:.1f} ms, policy {s['late_policy']}); state gaps {s['state_gaps']}.",
          f"cyclictest share of wake-ups over 1 ms: {100*share:.3f} %; misses / that share: {(m['total']/cyc)/share if share else float('nan'):.2f}."]
lock = json.load(open(f"{out}/lockstep/summary.json"))
lines += ["", f"Lockstep: {lock['steps_per_second']:.0f} steps/s.", "",
          "| process | RSS (MiB) |", "|---|---|"]
for name, rss in s["rss_bytes"].items():
    lines.append(f"| {name} | {rss/1048576:.1f} |" if rss else f"| {name} | - |")
a = s["allocations"]
lines += ["", f"Loop-thread allocations in steady state: plant {a['plant_steady']} for {a['plant_cycles']} cycles, "
          f"controller {a['controller_steady']} for {a['controller_cycles']} cycles (one per iceoryx2 loan; see "
          f"steady_loans in plant.json / controller.json).", "",
          f"Percentile plot: {out}/run/figures/latency_percentiles.png; histograms: {out}/run/*.hgrm."]
open(f"{out}/report.md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY
