#!/usr/bin/env bash
# quadsim launch script: builds in release, starts planner, controller and plant (in that order,
# each after the previous one reported ready), supervises them, stops all three cleanly on Ctrl-C
# or SIGTERM, and prints the run's one-screen summary.
set -uo pipefail

usage() {
  cat <<'EOF'
Usage: ./launch.sh [OPTIONS]

Runs the paper's scenario (or --config FILE) through three processes, plant-proc,
controller-proc and planner-proc, exchanging samples through iceoryx2 shared memory at 1 kHz.
--controller CMD flies your own controller in place of controller-proc.
Writes trajectory.csv, the latency histograms (*.hgrm), each process's report and summary.json
into the output folder.

Options:
  --lockstep           the plant waits for each command instead of the clock (deterministic,
                       as fast as the loop allows; bit-identical to quadsim-sim)
  --duration SECONDS   simulated duration (default: the scenario's run.duration, 40 s)
  --config FILE        scenario file (TOML); default: the paper's scenario
  --vehicles N         fly a fleet of N vehicles (overrides the scenario's [fleet] vehicles;
                       default 1): every sample carries all N, one entry per vehicle
  --out DIR            output folder (default: runs/<date>-<time>-<mode>)
  --prefix PREFIX      iceoryx2 prefix of the run (default: quadsim_); a prefix in use by a
                       running launch is refused
  --rt | --no-rt       SCHED_FIFO (controller 82, plant 81) + mlockall (default: --rt as root)
  --mlock MODE         how --rt locks the plant's and controller's memory: on-fault (each page
                       once touched, default: 8.6-9.9 MiB peak, 0 page faults in steady state) or
                       all (every mapped page, including code never run: 11-13 MiB)
  --plant-core N       CPU of the plant loop      (default: 1 on a machine with 2+ CPUs)
  --controller-core N  CPU of the controller loop (default: same CPU as the plant, measured best)
  --planner-core N     CPU of the planner         (default: 0)
  --threads N          threads of the plant's and of the controller's loop, 1 or 2 (default:
                       2 from 500 vehicles (--vehicles) on a machine with 2+ CPUs, else 1): with
                       2, a helper thread on the other CPU shares each tick's per-vehicle work
  --poll-us N          busy-poll N us before blocking on an event (default: 0 in real time;
                       200 in lockstep, where plant and controller get a CPU each)
  --controller CMD     run the command line CMD in place of controller-proc, with the arguments
                       controller-proc gets appended (--prefix, --out, --config, --duration,
                       --vehicles, --lockstep, --ready-file, --core, --fifo, --mlock, --poll-us)
                       and the same supervision, restarts, reports and summary; e.g.
                       --controller "python3 python/examples/se3_controller.py"
                       (docs/BRING-YOUR-OWN.md). CMD is split into words at spaces and runs
                       in this checkout's folder.
  --remote-controller HOSTCMD
                       run the controller on another host, linked by two quadsim-bridge
                       processes over Zenoh (docs/BRIDGE.md): HOSTCMD prefixes every command
                       of that host (e.g. "ip netns exec B"; the host must see this folder,
                       as a network namespace does), or is "print": print the commands to run
                       there and wait for them
  --remote LIST        the processes that run on the other host, comma-separated, from
                       controller, planner, recorder (e.g. planner,recorder); with
                       --remote-host. The plant stays here: it owns the clock
  --remote-host HOSTCMD  how to reach the other host for --remote: as for
                       --remote-controller (a command prefix, or print)
  --remote-prefix PREFIX  iceoryx2 prefix on the other host (default: --prefix)
  --bridge-listen ENDPOINT  Zenoh endpoint this host's bridge listens on (default
                       tcp/0.0.0.0:7447)
  --bridge-connect ENDPOINT  Zenoh endpoint the other host's bridge connects to (default:
                       the listen endpoint; give this host's address when it listens on 0.0.0.0)
  --bridge-core N      CPU of both bridges (default: the plant's in real time, the planner's
                       in lockstep)
  --bridge-arg ARG     one more argument for this host's bridge, e.g. fault injection
                       (--delay-us 2000, --loss 0.01; quadsim-bridge --help); repeatable
  --remote-bridge-arg ARG  the same for the other host's bridge
  --no-record          no flight recorder (no flight.mcap, no figures)
  --live [ADDR]        the flight recorder also serves the run live over the Foxglove WebSocket
                       protocol on ADDR (IP:PORT, default 127.0.0.1:8765): open
                       ws://127.0.0.1:8765 in Foxglove (docs/LIVE.md). Same topics and schemas
                       as flight.mcap; the per-tick topics are decimated for the view (see
                       --live-every), the file keeps every message
  --live-every N       the live view sends the per-tick topics every N ticks (default 10, i.e.
                       100 Hz; 1: every sample)
  --no-trajectory      no trajectory.csv (metrics and outcomes.csv are still made): the default
                       for a real-time fleet of more than 100 vehicles (--vehicles), whose every
                       row of every tick a CSV writer does not keep up with
  --trajectory         trajectory.csv even then
  --log-every K        a fleet's states, commands and cycle reports go into flight.mcap every K
                       ticks (default: every tick in lockstep and up to 100 vehicles; in real
                       time one tick in ceil(N / 100)); the others are counted as decimated
  --log-segment SECONDS  split the flight log into complete MCAP files of this many simulated
                       seconds (flight.mcap, flight.001.mcap, ...; default 600, 60 for a fleet
                       of 1000 vehicles or more, between them 60000/N; 0: one file);
                       the recorder's memory stays flat for any run length
  --restarts N         restart a controller or planner that dies, up to N times each (default 3;
                       the plant's failsafe flies the vehicle meanwhile); a dead plant ends the run
  --allow-log-loss     exit 0 even when trajectory.csv or flight.mcap lost samples (the loss
                       is still counted and shown)
  --no-build           use the binaries in target/release as they are
  -h, --help           this text

Exit status:
  0    the run completed and every log is whole
  1    a process failed or died (summary.json names it and how it ended)
  2    a bad option
  3    the run completed but a log lost samples (real time: the deadline beats the log; the
       loss per topic is in the summary), or a bridge lost frames on the link (counted in
       bridge-*.json); --allow-log-loss turns the log's loss into 0
  130  stopped by a signal (the partial run is kept)
EOF
}

lockstep=0 duration="" vehicles="" config="" out="" prefix="" rt=auto build=1 poll_us="" record=1 trajectory="" restarts=3 mlock=on-fault allow_log_loss=0 log_segment="" log_every=""
live_addr="" live_every=""
plant_core="" controller_core="" planner_core="" threads="" controller_cmd=""
remote_host="" remote_roles="" remote_controller_given=0 remote_prefix="" bridge_listen="" bridge_connect="" bridge_core=""
bridge_args=() remote_bridge_args=()
need_value() { [ $# -ge 2 ] && [ -n "$2" ] || { echo "launch.sh: $1 needs a value (try --help)" >&2; exit 2; }; }
while [ $# -gt 0 ]; do
  case "$1" in
    --lockstep) lockstep=1 ;;
    --duration) need_value "$@"; duration=$2; shift ;;
    --vehicles) need_value "$@"; vehicles=$2; shift ;;
    --config) need_value "$@"; config=$2; shift ;;
    --out) need_value "$@"; out=$2; shift ;;
    --prefix) need_value "$@"; prefix=$2; shift ;;
    --rt) rt=on ;;
    --no-rt) rt=off ;;
    --mlock) need_value "$@"; mlock=$2; shift ;;
    --plant-core) need_value "$@"; plant_core=$2; shift ;;
    --controller-core) need_value "$@"; controller_core=$2; shift ;;
    --planner-core) need_value "$@"; planner_core=$2; shift ;;
    --poll-us) need_value "$@"; poll_us=$2; shift ;;
    --threads) need_value "$@"; threads=$2; shift ;;
    --no-build) build=0 ;;
    --no-record) record=0 ;;
    --no-trajectory) trajectory=0 ;;
    --trajectory) trajectory=1 ;;
    --allow-log-loss) allow_log_loss=1 ;;
    --log-segment) need_value "$@"; log_segment=$2; shift ;;
    --log-every) need_value "$@"; log_every=$2; shift ;;
    --live)
      # The address is optional: the next word, unless it is an option.
      if [ $# -ge 2 ] && [ -n "$2" ] && [ "${2#-}" = "$2" ]; then live_addr=$2; shift; else live_addr=127.0.0.1:8765; fi ;;
    --live-every) need_value "$@"; live_every=$2; shift ;;
    --restarts) need_value "$@"; restarts=$2; shift ;;
    --controller) need_value "$@"; controller_cmd=$2; shift ;;
    --remote-controller) need_value "$@"; remote_host=$2; remote_controller_given=1; shift ;;
    --remote-host) need_value "$@"; remote_host=$2; shift ;;
    --remote) need_value "$@"; remote_roles=$2; shift ;;
    --remote-prefix) need_value "$@"; remote_prefix=$2; shift ;;
    --bridge-listen) need_value "$@"; bridge_listen=$2; shift ;;
    --bridge-connect) need_value "$@"; bridge_connect=$2; shift ;;
    --bridge-core) need_value "$@"; bridge_core=$2; shift ;;
    --bridge-arg) need_value "$@"; bridge_args+=("$2"); shift ;;
    --remote-bridge-arg) need_value "$@"; remote_bridge_args+=("$2"); shift ;;
    -h | --help) usage; exit 0 ;;
    *) echo "launch.sh: unknown option '$1' (try --help)" >&2; exit 2 ;;
  esac
  shift
done

if [ -n "$duration" ] && ! [[ $duration =~ ^[0-9]+([.][0-9]+)?$ ]]; then
  echo "launch.sh: --duration '$duration' is not a number of seconds (e.g. 40 or 12.5)" >&2
  exit 2
fi
if [ -n "$vehicles" ] && ! [[ $vehicles =~ ^[0-9]+$ ]]; then
  echo "launch.sh: --vehicles '$vehicles' is not a whole number of vehicles (1 to 4096)" >&2
  exit 2
fi
if [ -n "$config" ] && [ ! -f "$config" ]; then
  echo "launch.sh: --config '$config': no such file" >&2
  exit 2
fi
if [ -n "$log_every" ] && ! [[ $log_every =~ ^[1-9][0-9]*$ ]]; then
  echo "launch.sh: --log-every '$log_every' is not a whole number of ticks >= 1 (1: every tick)" >&2
  exit 2
fi
if [ -n "$log_segment" ] && ! [[ $log_segment =~ ^[0-9]+([.][0-9]+)?$ ]]; then
  echo "launch.sh: --log-segment '$log_segment' is not a number of seconds (e.g. 600; 0: one file)" >&2
  exit 2
fi
if [ -n "$live_addr" ] && ! [[ $live_addr =~ ^(\[[0-9A-Fa-f:.]+\]|[0-9.]+):[0-9]+$ ]]; then
  echo "launch.sh: --live '$live_addr' is not an address IP:PORT (e.g. 127.0.0.1:8765 or 0.0.0.0:8765)" >&2
  exit 2
fi
if [ -n "$live_every" ] && ! [[ $live_every =~ ^[1-9][0-9]*$ ]]; then
  echo "launch.sh: --live-every '$live_every' is not a whole number of ticks >= 1" >&2
  exit 2
fi
if [ -n "$live_addr" ] && [ "$record" = 0 ]; then
  echo "launch.sh: --live needs the flight recorder, which serves it: drop --no-record" >&2
  exit 2
fi
if [ "$mlock" != all ] && [ "$mlock" != on-fault ]; then
  echo "launch.sh: --mlock '$mlock' is not a mode (all or on-fault)" >&2
  exit 2
fi
if ! [[ $restarts =~ ^[0-9]+$ ]]; then
  echo "launch.sh: --restarts '$restarts' is not a whole number" >&2
  exit 2
fi
if [ -n "$threads" ] && ! [[ $threads =~ ^[12]$ ]]; then
  echo "launch.sh: --threads '$threads' is not valid: 1 or 2" >&2
  exit 2
fi
if [ -n "$poll_us" ] && ! [[ $poll_us =~ ^[0-9]+$ ]]; then
  echo "launch.sh: --poll-us '$poll_us' is not a whole number of microseconds" >&2
  exit 2
fi
for v in "$plant_core" "$controller_core" "$planner_core" "$bridge_core"; do
  if [ -n "$v" ] && ! [[ $v =~ ^[0-9]+$ ]]; then
    echo "launch.sh: CPU '$v' is not a CPU number (0..$(($(nproc) - 1)))" >&2
    exit 2
  fi
done

root=$(cd "$(dirname "$0")" && pwd)
cd "$root" || exit 1
# --controller: CMD runs in the checkout folder, like every process of the run.
controller_argv=()
if [ -n "$controller_cmd" ]; then
  read -r -a controller_argv <<<"$controller_cmd"
  if [ "${#controller_argv[@]}" -eq 0 ]; then
    echo "launch.sh: --controller '$controller_cmd' is not a command line (e.g. \"python3 python/examples/se3_controller.py\")" >&2
    exit 2
  fi
  if ! command -v "${controller_argv[0]}" >/dev/null; then
    echo "launch.sh: --controller '$controller_cmd': '${controller_argv[0]}' is not a command on PATH nor an executable file" >&2
    exit 2
  fi
fi
# --remote-controller / --remote-host: HOSTCMD prefixes every command of the other host.
if [ "$remote_controller_given" = 1 ] && [ -n "$remote_roles" ]; then
  echo "launch.sh: give --remote-controller HOSTCMD, or --remote LIST with --remote-host HOSTCMD, not both" >&2
  exit 2
fi
[ "$remote_controller_given" = 1 ] && remote_roles=controller
if [ -n "$remote_roles" ] && [ -z "$remote_host" ]; then
  echo "launch.sh: --remote '$remote_roles' needs --remote-host HOSTCMD (e.g. \"ip netns exec B\", or print)" >&2
  exit 2
fi
if [ -n "$remote_host" ] && [ -z "$remote_roles" ]; then
  echo "launch.sh: --remote-host needs --remote LIST (controller, planner, recorder)" >&2
  exit 2
fi
IFS=, read -r -a remote_list <<<"$remote_roles"
for r in "${remote_list[@]}"; do
  case "$r" in
    controller | planner | recorder) ;;
    plant) echo "launch.sh: --remote '$remote_roles': the plant stays on this host (it owns the clock); valid: controller, planner, recorder" >&2; exit 2 ;;
    *) echo "launch.sh: --remote '$remote_roles': unknown process '$r'; valid: controller, planner, recorder" >&2; exit 2 ;;
  esac
done
# is_remote ROLE: does ROLE run on the other host?
is_remote() { [[ ",$remote_roles," == *",$1,"* ]]; }
if is_remote recorder && [ "$record" = 0 ]; then
  echo "launch.sh: --remote names the recorder and --no-record turns it off: drop one" >&2
  exit 2
fi
remote_argv=()
if [ -n "$remote_host" ] && [ "$remote_host" != print ]; then
  read -r -a remote_argv <<<"$remote_host"
  if ! command -v "${remote_argv[0]}" >/dev/null; then
    echo "launch.sh: --remote-host/--remote-controller '$remote_host': '${remote_argv[0]}' is not a command (e.g. \"ip netns exec B\", or print)" >&2
    exit 2
  fi
fi
if [ -z "$remote_host" ] && { [ -n "$remote_prefix" ] || [ -n "$bridge_core" ] || [ -n "$bridge_listen" ] || [ -n "$bridge_connect" ] || [ "${#bridge_args[@]}" -gt 0 ] || [ "${#remote_bridge_args[@]}" -gt 0 ]; }; then
  echo "launch.sh: --remote-prefix, --bridge-* and --remote-bridge-arg need --remote-controller or --remote" >&2
  exit 2
fi
mode=$([ "$lockstep" = 1 ] && echo lockstep || echo realtime)
if [ -z "$trajectory" ]; then
  trajectory=1
  if [ "$mode" = realtime ] && [ "${vehicles:-1}" -gt 100 ]; then
    trajectory=0
    echo "launch.sh: no trajectory.csv for a real-time fleet of more than 100 vehicles (a row per vehicle and tick is more than the disk writer keeps up with; the metrics and outcomes.csv see every tick); --trajectory writes it anyway" >&2
  fi
fi
[ -n "$out" ] || out="runs/$(date +%Y%m%d-%H%M%S)-$mode"
[ -n "$prefix" ] || prefix="quadsim_"

if [ "$build" = 1 ]; then
  echo "launch.sh: building (cargo build --release --locked --bins) ..." >&2
  if ! cargo build --release --locked --bins -q; then
    echo "launch.sh: the build failed" >&2
    exit 1
  fi
fi
bin="$root/target/release"
bins=(plant-proc controller-proc planner-proc quadsim-recorder quadsim-log quadsim-summary)
[ -n "$remote_host" ] && bins+=(quadsim-bridge)
for b in "${bins[@]}"; do
  [ -x "$bin/$b" ] || { echo "launch.sh: $bin/$b is missing; run without --no-build" >&2; exit 1; }
done

mkdir -p "$out" || exit 1
# Placement and real-time settings (measured on a 2-vCPU VM, see docs/REALTIME.md).
# Real time: plant and controller share CPU 1 (waking a process on the other vCPU costs
# 50-100 us here), FIFO, event wake-ups. Lockstep: a CPU each and busy polling, SCHED_OTHER
# (a FIFO spinner is throttled by the kernel).
cpus=$(nproc)
rt_option=$rt
if [ "$lockstep" = 1 ]; then
  [ "$cpus" -ge 2 ] && : "${plant_core:=1}" "${controller_core:=0}" "${planner_core:=0}"
  if [ -z "$poll_us" ]; then poll_us=$([ "$cpus" -ge 2 ] && echo 200 || echo 0); fi
  [ "$rt" = auto ] && rt=off
else
  [ "$cpus" -ge 2 ] && : "${plant_core:=1}" "${controller_core:=$plant_core}" "${planner_core:=0}"
  : "${poll_us:=0}"
  [ "$rt" = auto ] && rt=$([ "$(id -u)" = 0 ] && echo on || echo off)
fi
if [ -z "$threads" ]; then
  threads=$([ "$cpus" -ge 2 ] && [ "${vehicles:-1}" -ge 500 ] && echo 2 || echo 1)
fi
if [ "$threads" = 2 ] && [ "$cpus" -lt 2 ]; then
  echo "launch.sh: --threads 2 needs 2 CPUs; this machine has $cpus" >&2
  exit 2
fi
# A loop's helper runs on the other CPU than the loop.
other_cpu() { if [ "${1:-0}" = 0 ]; then echo 1; else echo 0; fi; }
helper() { [ "$threads" = 2 ] && echo "--helper-core $(other_cpu "$1")"; }
common=(--prefix "$prefix" --out "$out")
[ -n "$config" ] && common+=(--config "$config")
[ -n "$duration" ] && common+=(--duration "$duration")
[ -n "$vehicles" ] && common+=(--vehicles "$vehicles")
# Every process of a lockstep run knows it: the services it creates never overflow (nothing lost).
[ "$lockstep" = 1 ] && common+=(--lockstep)
plant_rt=() controller_rt=()
# The controller above the plant: on a shared CPU it runs the moment the state is published.
recorder_rt=()
recorder_args=()
[ -n "$log_segment" ] && recorder_args=(--segment-seconds "$log_segment")
[ -n "$log_every" ] && recorder_args+=(--fleet-log-every "$log_every")
[ -n "$live_addr" ] && recorder_args+=(--live "$live_addr")
[ -n "$live_every" ] && recorder_args+=(--live-every "$live_every")
[ "$rt" = on ] && plant_rt=(--fifo 81 --mlock "$mlock") controller_rt=(--fifo 82 --mlock "$mlock") recorder_rt=(--fifo 10)
core() { [ -n "$1" ] && echo "--core $1"; }

fifo="$out/.ready"
rm -f "$fifo"
mkfifo "$fifo" || exit 1
exec 3<>"$fifo"

declare -A pid=() ended=()
names=()
stopping=0 flying=0
# label NAME: how messages name a process ("controller (CMD)" for --controller).
label() {
  if [ "$1" = controller ] && [ -n "$controller_cmd" ]; then echo "controller ($controller_cmd)"
  elif [ "$1" = bridge ] || [ "$1" = remote-bridge ]; then echo "quadsim-bridge ($1)"
  else echo "$1-proc"; fi
}
# how RC: how a process ended, from its wait status.
how() {
  if [ "$1" -gt 128 ]; then
    echo "killed by signal $(($1 - 128)) (SIG$(kill -l $(($1 - 128)) 2>/dev/null || echo '?'))"
  else
    echo "exit status $1"
  fi
}

# summarize: writes summary.json from the reports that exist (naming each process that wrote
# none, and how it ended), prints the one-screen summary and draws the figures. Returns 3 when
# a log lost samples (unless --allow-log-loss), 1 when the summary itself failed.
summarize() {
  local args=(--out "$out") n rc
  for n in "${!ended[@]}"; do args+=(--ended "$n=${ended[$n]}"); done
  [ "$allow_log_loss" = 1 ] && args+=(--allow-log-loss)
  "$bin/quadsim-summary" "${args[@]}"
  rc=$?
  if [ "$record" = 1 ] && [ -s "$out/flight.mcap" ]; then
    "$bin/quadsim-log" plot --mcap "$out/flight.mcap" --out "$out/figures" || rc=1
  fi
  return "$rc"
}
on_signal() {
  stopping=1
  for n in "${names[@]}"; do kill -TERM "${pid[$n]}" 2>/dev/null; done
}
trap on_signal INT TERM

log_tail() {
  [ -s "$out/$1.log" ] && { echo "---- last lines of $out/$1.log ----" >&2; tail -n 15 "$out/$1.log" >&2; }
}

fail() {
  echo "launch.sh: $1" >&2
  for n in "${names[@]}"; do kill -TERM "${pid[$n]}" 2>/dev/null; done
  local n rc
  for n in "${names[@]}"; do
    wait "${pid[$n]}" 2>/dev/null
    rc=$?
    [ -n "${ended[$n]:-}" ] || ended[$n]=$(how "$rc")
  done
  shift
  for n in "$@"; do log_tail "$n"; done
  rm -f "$fifo"
  # Once the flight began, the run's summary is written whatever died.
  [ "$flying" = 1 ] && summarize
  exit 1
}

# spawn NAME ARGS...: starts a process (its readiness line comes later, see await_ready).
spawn() {
  local name=$1
  shift
  if [ "$name" = plant ]; then
    "$@" --ready-file "$fifo" 2> >(tee "$out/$name.log" >&2) &
  else
    "$@" --ready-file "$fifo" 2>"$out/$name.log" &
  fi
  pid[$name]=$!
  names+=("$name")
}
# await_ready LINE NAME...: waits for the readiness line LINE while the processes NAME... live
# (the first named is the one waited for; a named process that is "-" is not watched).
await_ready() {
  local want=$1 line
  shift
  while ! read -r -t 1 -u 3 line; do
    [ "$stopping" = 1 ] && fail "stopped while starting $1"
    local w
    for w in "$@"; do
      [ "$w" = - ] && continue
      if ! kill -0 "${pid[$w]}" 2>/dev/null; then
        wait "${pid[$w]}"
        local rc=$? n logs=("$w")
        # A peer that died first (e.g. a planner that refused the controller's contract) is named too.
        for n in "${names[@]}"; do
          [ "$n" != "$w" ] && ! kill -0 "${pid[$n]}" 2>/dev/null && logs+=("$n")
        done
        fail "$(label "$w") exited before it was ready (status $rc)" "${logs[@]}"
      fi
    done
  done
  [ "$line" = "$want" ] || fail "unexpected readiness line '$line' while starting $1"
}
# start NAME ARGS...: starts a process and waits for its readiness line.
start() {
  spawn "$@"
  await_ready "$1 ready" "$1"
}

echo "launch.sh: $mode run, output $out, prefix $prefix, rt $rt, poll ${poll_us} us, threads $threads, CPUs plant ${plant_core:--} controller ${controller_core:--} planner ${planner_core:--}" >&2
[ -n "$live_addr" ] && echo "launch.sh: live view on ws://$live_addr (open it in Foxglove; docs/LIVE.md)" >&2
declare -A cmd=() restarted=()
[ "${#controller_argv[@]}" -gt 0 ] || controller_argv=("$bin/controller-proc")
# The arguments every process gets on each host (the other host has its own prefix).
remote_common=("${common[@]}")
[ -n "$remote_host" ] && remote_common[1]=${remote_prefix:-$prefix}
planner_args=($(core "$planner_core"))
recorder_full=("$bin/quadsim-recorder" "${recorder_rt[@]}" "${recorder_args[@]}" $(core "$planner_core"))
controller_args=("${controller_rt[@]}" --poll-us "$poll_us" $(core "$controller_core") $(helper "$controller_core"))
# The processes here start first: the planner refuses a prefix already in use.
if ! is_remote planner; then
  # shellcheck disable=SC2046
  start planner "$bin/planner-proc" "${common[@]}" --exclusive "${planner_args[@]}"
  cmd[planner]="$bin/planner-proc ${common[*]} ${planner_args[*]}"
fi
if [ "$record" = 1 ] && ! is_remote recorder; then
  start recorder "${recorder_full[0]}" "${common[@]}" "${recorder_full[@]:1}"
fi
if [ -n "$remote_host" ]; then
  # The other host's processes, linked by a bridge on each host (docs/BRIDGE.md).
  : "${bridge_listen:=tcp/0.0.0.0:7447}" "${bridge_connect:=$bridge_listen}"
  here=plant there=""
  for r in controller planner recorder; do
    if is_remote "$r"; then there+=${there:+,}$r
    elif [ "$r" != recorder ] || [ "$record" = 1 ]; then here+=,$r; fi
  done
  # Every hop of the loop crosses the bridges: SCHED_FIFO below the loop (also in lockstep, as
  # root: they never spin), and in real time on the loop's CPU (no wake-up across vCPUs; the
  # loop's processes sleep most of each tick).
  bridge_rt=()
  if [ "$rt" = on ] || { [ "$rt_option" = auto ] && [ "$(id -u)" = 0 ]; }; then bridge_rt=(--fifo 80); fi
  [ "$lockstep" = 1 ] || : "${bridge_core:=$plant_core}"
  : "${bridge_core:=$planner_core}"
  remote_bridge=("$bin/quadsim-bridge" "${remote_common[@]}" --run "$prefix" $(core "$bridge_core") "${bridge_rt[@]}" --here "$there" --there "$here" --connect "$bridge_connect" "${remote_bridge_args[@]}")
  announce=()
  [ "$remote_host" = print ] && announce=(--announce-ready --peer-timeout 3600)
  spawn bridge "$bin/quadsim-bridge" "${common[@]}" --run "$prefix" $(core "$bridge_core") "${bridge_rt[@]}" --here "$here" --there "$there" --listen "$bridge_listen" "${announce[@]}" "${bridge_args[@]}"
  if [ "$remote_host" = print ]; then
    echo "launch.sh: run these on the other host (in this order, from a checkout of the same commit):" >&2
    echo "  ${remote_bridge[*]} &" >&2
    is_remote planner && echo "  $bin/planner-proc ${remote_common[*]} ${planner_args[*]} &" >&2
    is_remote recorder && echo "  ${recorder_full[0]} ${remote_common[*]} ${recorder_full[*]:1} &" >&2
    is_remote controller && echo "  ${controller_argv[*]} ${remote_common[*]} ${controller_args[*]}" >&2
    echo "launch.sh: waiting for them (the bridge says when each is up) ..." >&2
    await_ready "bridge ready" bridge
    # The bridge announces the other host's processes as they come up, in any order.
    waiting=" ${there//,/ } "
    while [ -n "${waiting// /}" ]; do
      if read -r -t 1 -u 3 line; then
        r=${line% ready}
        [ "$line" = "$r ready" ] && [[ $waiting == *" $r "* ]] || fail "unexpected readiness line '$line' while waiting for ${waiting}" bridge
        waiting=${waiting/ $r / }
        echo "launch.sh: $r is up on the other host" >&2
      elif [ "$stopping" = 1 ]; then
        fail "stopped while waiting for the other host"
      elif ! kill -0 "${pid[bridge]}" 2>/dev/null; then
        fail "$(label bridge) exited while waiting for the other host" bridge
      fi
    done
  else
    spawn remote-bridge "${remote_argv[@]}" "${remote_bridge[@]}"
    await_ready "bridge ready" bridge remote-bridge
    await_ready "bridge ready" bridge remote-bridge
    if is_remote planner; then
      start planner "${remote_argv[@]}" "$bin/planner-proc" "${remote_common[@]}" "${planner_args[@]}"
      cmd[planner]="${remote_argv[*]} $bin/planner-proc ${remote_common[*]} ${planner_args[*]}"
    fi
    if is_remote recorder; then
      start recorder "${remote_argv[@]}" "${recorder_full[0]}" "${remote_common[@]}" "${recorder_full[@]:1}"
    fi
    if is_remote controller; then
      controller_argv=("${remote_argv[@]}" "${controller_argv[@]}")
      start controller "${controller_argv[@]}" "${remote_common[@]}" "${controller_args[@]}"
    fi
  fi
fi
controller_common=("${common[@]}")
is_remote controller && controller_common=("${remote_common[@]}")
if ! is_remote controller; then
  start controller "${controller_argv[@]}" "${common[@]}" "${controller_args[@]}"
fi
cmd[controller]="${controller_argv[*]} ${controller_common[*]} ${controller_args[*]}"
plant_args=("${common[@]}" "${plant_rt[@]}" --poll-us "$poll_us")
[ "$trajectory" = 0 ] && plant_args+=(--no-trajectory)
# The plant's stderr goes through tee (for plant.log): tell it whether a person is watching.
if [ -t 2 ]; then plant_args+=(--status-line always); else plant_args+=(--status-line never); fi
# shellcheck disable=SC2046
start plant "$bin/plant-proc" "${plant_args[@]}" $(core "$plant_core") $(helper "$plant_core")
flying=1

# Supervise: the run ends when the plant ends. A dead plant stops everything; a dead controller
# or planner is restarted (the plant's failsafe flies meanwhile), or, with no restarts left, the
# flight goes on without it (failsafe landing, or hovering at the last reference); a dead
# recorder leaves its flushed log.
status=0
declare -A live=()
for n in "${names[@]}"; do live[$n]=${pid[$n]}; done
plant_done_at=""
while [ "${#live[@]}" -gt 0 ]; do
  done_pid=""
  if [ -n "$plant_done_at" ]; then
    # The plant finished: the others end on its last state; give them 5 s, then stop them.
    if [ $((SECONDS - plant_done_at)) -ge 5 ]; then
      for n in "${!live[@]}"; do
        echo "launch.sh: $(label "$n") did not end with the run; stopping it" >&2
        kill -TERM "${live[$n]}" 2>/dev/null
      done
      plant_done_at=$((SECONDS + 1000))
    fi
    read -r -t 0.05 -u 3 _ignored # a short wait (the readiness pipe stays silent now)
    for n in "${!live[@]}"; do
      if ! kill -0 "${live[$n]}" 2>/dev/null; then
        wait "${live[$n]}"
        rc=$?
        ended[$n]=$(how "$rc")
        unset "live[$n]"
        if { [ "$n" = bridge ] || [ "$n" = remote-bridge ]; } && [ "$rc" -eq 3 ]; then
          echo "launch.sh: $(label "$n") lost frames on the link (bridge-*.json counts them)" >&2
          [ "$status" = 0 ] && status=3
        elif [ "$rc" -ne 0 ] && [ "$rc" -ne 143 ] && [ "$stopping" = 0 ]; then
          status=1
          echo "launch.sh: $(label "$n") ended with status $rc" >&2
          log_tail "$n"
        fi
      fi
    done
    continue
  fi
  wait -n -p done_pid "${live[@]}"
  rc=$?
  if [ -z "${done_pid:-}" ]; then
    # A trapped signal interrupted wait, or bash had already reaped the process: find who is
    # gone (never spin on a pid that no longer exists).
    for n in "${!live[@]}"; do
      if ! kill -0 "${live[$n]}" 2>/dev/null; then
        wait "${live[$n]}" 2>/dev/null
        rc=$?
        done_pid=${live[$n]}
        break
      fi
    done
    if [ -z "$done_pid" ]; then
      read -r -t 0.1 -u 3 _ignored
      continue
    fi
  fi
  for n in "${!live[@]}"; do
    [ "${live[$n]}" = "$done_pid" ] || continue
    unset "live[$n]"
    ended[$n]=$(how "$rc")
    if [ "$n" = plant ]; then
      [ "$rc" -eq 0 ] || [ "$stopping" = 1 ] || fail "plant-proc failed (exit status $rc); stopped the others" plant
      plant_done_at=$SECONDS
      continue
    fi
    [ "$rc" -eq 0 ] || [ "$stopping" = 1 ] || [ -z "${live[plant]:-}" ] && continue
    if ! kill -0 "${live[plant]}" 2>/dev/null; then
      wait "${live[plant]}" 2>/dev/null
      ended[plant]=$(how $?)
      fail "plant-proc died (and $(label "$n") with it); stopped the others" plant
    fi
    if { [ "$n" = controller ] || [ "$n" = planner ]; } && [ "${restarted[$n]:-0}" -lt "$restarts" ]; then
      # The plant's failsafe flies the vehicle while a new process starts and takes over.
      restarted[$n]=$((${restarted[$n]:-0} + 1))
      echo "launch.sh: $(label "$n") died (exit status $rc); restarting it (${restarted[$n]}/$restarts)" >&2
      cp "$out/$n.log" "$out/$n.${restarted[$n]}.log" 2>/dev/null
      # shellcheck disable=SC2086
      start "$n" ${cmd[$n]}
      live[$n]=${pid[$n]}
    else
      status=1
      echo "launch.sh: $(label "$n") died (exit status $rc); the flight goes on without it" >&2
      log_tail "$n"
    fi
  done
done
rm -f "$fifo"
exec 3>&-

summarize
case $? in
  0) ;;
  3) [ "$status" = 0 ] && status=3 ;;
  *) status=1 ;;
esac
for n in controller planner; do
  [ "${restarted[$n]:-0}" -gt 0 ] && echo "  $(label "$n") was restarted ${restarted[$n]} time(s) in flight (logs: $out/$n.*.log)"
done
if [ "$stopping" = 1 ]; then
  echo "launch.sh: stopped by signal; the partial run is in $out" >&2
  exit 130
fi
exit "$status"
