#!/usr/bin/env bash
# Deadline report: runs the real-time loop through ./launch.sh for DURATION seconds (default
# 600), once on the quiet machine and once under `stress-ng --cpu 2`, each time with cyclictest
# (rt-tests) measuring the machine's own 1 kHz wake-up latency alongside; then a lockstep run.
# Writes OUT/report.md (per-hop percentiles, misses by kind against cyclictest's share over
# 1 ms, lockstep steps/s, RSS, page faults and allocations per cycle), the .hgrm files and the
# percentile PNG of each phase.
#   bench/scripts/deadline-report.sh [DURATION] [OUT] [extra launch.sh options...]
# PHASES="plain" (or "stress") runs one phase only; the default is "plain stress".
set -euo pipefail
cd "$(dirname "$0")/../.."
usage() { sed -n '2,10p' "$0" | sed 's/^# \{0,1\}//'; }
case "${1:-}" in -h | --help) usage; exit 0 ;; esac
duration=${1:-600}
out=${2:-runs/deadline-$(date +%Y%m%d-%H%M%S)}
shift $(($# >= 2 ? 2 : $#))
phases=${PHASES:-plain stress}
if ! [[ $duration =~ ^[0-9]+$ ]] || [ "$duration" -lt 5 ]; then
  echo "deadline-report: DURATION '$duration' must be a whole number of seconds >= 5" >&2
  exit 2
fi
for p in $phases; do
  [ "$p" = plain ] || [ "$p" = stress ] || { echo "deadline-report: PHASES has '$p'; valid: plain, stress" >&2; exit 2; }
done
command -v cyclictest >/dev/null || { echo "deadline-report: cyclictest missing: apt-get install rt-tests" >&2; exit 1; }
if [[ " $phases " == *" stress "* ]]; then
  command -v stress-ng >/dev/null || { echo "deadline-report: stress-ng missing: apt-get install stress-ng" >&2; exit 1; }
fi
mkdir -p "$out"
cargo build --release --locked --bins -q

load_pid=""
cleanup() { [ -n "$load_pid" ] && kill "$load_pid" 2>/dev/null; true; }
trap cleanup EXIT
for phase in $phases; do
  mkdir -p "$out/$phase"
  echo "deadline-report: $phase, ${duration} s ($(date +%H:%M:%S)) ..." >&2
  load_pid=""
  if [ "$phase" = stress ]; then
    stress-ng --cpu 2 --timeout "$((duration + 10))s" --quiet &
    load_pid=$!
    sleep 1
  fi
  cyclictest -m -t2 -a 0,1 -p 80 -i 1000 -D "$((duration + 2))" -q -h 1000 >"$out/$phase/cyclictest.txt" 2>&1 &
  ct=$!
  # Exit status 3 (a log lost samples) is a finding for the report, not a failure of it.
  rc=0
  ./launch.sh --no-build --duration "$duration" --out "$out/$phase/run" "$@" >"$out/$phase/launch.txt" 2>&1 || rc=$?
  [ "$rc" = 0 ] || [ "$rc" = 3 ] || { cat "$out/$phase/launch.txt"; exit 1; }
  wait "$ct"
  if [ -n "$load_pid" ]; then
    kill "$load_pid" 2>/dev/null || true
    wait "$load_pid" 2>/dev/null || true # killed: exit status 143
    load_pid=""
  fi
  cp "$out/$phase/run/figures/latency_percentiles.png" "$out/latency_percentiles_$phase.png" 2>/dev/null || true
done
echo "deadline-report: lockstep ..." >&2
./launch.sh --no-build --lockstep --no-record --out "$out/lockstep" >"$out/lockstep.txt" 2>&1

python3 - "$out" "$duration" "$phases" "$*" <<'PY'
import json, re, sys, platform, os, datetime
out, duration, phases, extra = sys.argv[1], sys.argv[2], sys.argv[3].split(), sys.argv[4]

def cyclic(path):
    ct = open(path).read()
    total = [int(x) for x in re.search(r"# Total: (.*)", ct).group(1).split()]
    over = [int(x) for x in re.search(r"# Histogram Overflows: (.*)", ct).group(1).split()]
    mx = [int(x) for x in re.search(r"# Max Latencies: (.*)", ct).group(1).split()]
    hist = {}
    for line in ct.splitlines():
        if re.match(r"^\d{6}", line):
            parts = [int(x) for x in line.split()]
            hist[parts[0]] = parts[1:]
    def pct(col, q):
        acc = 0
        for us in sorted(hist):
            acc += hist[us][col]
            if acc >= q * total[col]:
                return str(us)
        return "> 1000"
    return total, over, mx, pct

def mib(v):
    return f"{v/1048576:.1f}" if v else "-"

lines = [f"# Deadline report, {datetime.date.today()}", "",
         f"Machine: {platform.node()}, {os.cpu_count()} CPUs, kernel {platform.release()}.",
         f"Command: `PHASES=\"{' '.join(phases)}\" bench/scripts/deadline-report.sh {duration} {out} {extra}`"
         " (launch.sh real time; cyclictest -m -t2 -a 0,1 -p 80 -i 1000 alongside; the stress phase"
         " adds stress-ng --cpu 2).", ""]
goals = []
for phase in phases:
    s = json.load(open(f"{out}/{phase}/run/summary.json"))
    total, over, mx, pct = cyclic(f"{out}/{phase}/cyclictest.txt")
    cyc = s["cycles"]; m = s["misses"]
    share = sum(over) / sum(total)
    miss_share = m["total"] / cyc
    ratio = miss_share / share if share else (0.0 if miss_share == 0 else float("inf"))
    title = "quiet machine" if phase == "plain" else "under stress-ng --cpu 2"
    lines += [f"## {phase}: {title}, {duration} s", "",
              "| hop (us) | p50 | p90 | p99 | p99.9 | p99.99 | max | count |", "|---|---|---|---|---|---|---|---|"]
    for name, h in s["histograms_us"].items():
        lines.append(f"| {name} | {h['p50_us']:.1f} | {h['p90_us']:.1f} | {h['p99_us']:.1f} | {h['p99_9_us']:.1f} | {h['p99_99_us']:.1f} | {h['max_us']:.1f} | {h['count']} |")
    lines += ["", "| cyclictest, the floor (us) | p50 | p99 | p99.9 | p99.99 | max | wake-ups | > 1 ms |", "|---|---|---|---|---|---|---|---|"]
    for c in range(len(total)):
        lines.append(f"| CPU {c} | {pct(c,0.5)} | {pct(c,0.99)} | {pct(c,0.999)} | {pct(c,0.9999)} | {mx[c]} | {total[c]} | {over[c]} ({100*over[c]/total[c]:.3f} %) |")
    pf = s.get("page_faults", {})
    def faults(f):
        return f"{f['minor']} minor / {f['major']} major" if f else "-"
    a = s["allocations"]
    lines += ["",
              f"Cycles {cyc}; misses {m['total']} ({100*miss_share:.4f} %): host stall {m['host_stall']}, "
              f"controller woke late {m.get('controller_late_wake', '-')}, controller descheduled {m.get('controller_descheduled', '-')}, "
              f"loop {m['loop']}, unanswered {m.get('unanswered', '-')}, "
              f"controller absent {m['controller_absent']}; late commands {m['late_commands']}; "
              f"log loss {s.get('log_loss', {}).get('total', '-')}; steal {s.get('steal_ms')} ms; "
              f"plant slips {s['slips']} ({s['slipped_ms']:.1f} ms, policy {s['late_policy']}); state gaps {s['state_gaps']}.",
              f"cyclictest's share of wake-ups over 1 ms: {100*share:.4f} %; our misses / that share: {ratio:.2f} (goal <= 1.2).",
              "",
              "| process | peak RSS, VmHWM (MiB) | RSS at its report (MiB) |", "|---|---|---|"]
    peak = s.get("peak_rss_bytes", {})
    for name, rss in s["rss_bytes"].items():
        lines.append(f"| {name} | {mib(peak.get(name))} | {mib(rss)} |")
    lines += ["",
              f"Memory lock: {pf.get('memory_lock', '-')}; loop-thread page faults in steady state: plant {faults(pf.get('plant_steady'))}, "
              f"controller {faults(pf.get('controller_steady'))}.",
              f"Loop-thread heap allocations in steady state: plant {a['plant_steady']} for {a['plant_cycles']} cycles, "
              f"controller {a['controller_steady']} for {a['controller_cycles']} cycles (iceoryx2 0.10 allocates once per "
              f"loan; compare steady_loans in plant.json / controller.json).",
              f"Percentile plot: latency_percentiles_{phase}.png; histograms: {phase}/run/*.hgrm.", ""]
    goals.append((phase, m["loop"], ratio, s.get("peak_rss_bytes", s["rss_bytes"])))
lock = json.load(open(f"{out}/lockstep/summary.json"))
lines += ["## Goals", "", "| goal | phase | measured | |", "|---|---|---|---|"]
for phase, loop, ratio, rss in goals:
    lines.append(f"| 0 loop misses | {phase} | {loop} | {'met' if loop == 0 else 'missed'} |")
    lines.append(f"| misses <= 1.2x cyclictest's share over 1 ms | {phase} | {ratio:.2f}x | {'met' if ratio <= 1.2 else 'missed'} |")
    worst = max((v for v in rss.values() if v), default=0)
    lines.append(f"| peak RSS <= 10 MiB per process | {phase} | largest {mib(worst)} MiB | {'met' if worst <= 10 * 1048576 else 'missed'} |")
sps = lock["steps_per_second"]
lines.append(f"| lockstep >= 100 000 steps/s | lockstep | {sps:.0f} | {'met' if sps >= 1e5 else 'missed'} |")
open(f"{out}/report.md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY
