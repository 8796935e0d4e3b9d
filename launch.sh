#!/usr/bin/env bash
# quadsim's launch script: builds what a run needs in release (cargo's own progress shown),
# then hands every option to `quadsim run`, which starts, supervises and summarises the run
# (./launch.sh --help, or target/release/quadsim run --help). --no-build skips the build.
set -euo pipefail
root=$(cd "$(dirname "$0")" && pwd)
cd "$root"
build=1
args=()
bins=(--bin quadsim --bin plant-proc --bin controller-proc --bin planner-proc --bin quadsim-recorder)
for a in "$@"; do
  case "$a" in
    --no-build) build=0 ;;
    # The bridge (Zenoh) is built only for a run across hosts.
    --remote | --remote-controller | --remote-host) bins+=(--bin quadsim-bridge) args+=("$a") ;;
    *) args+=("$a") ;;
  esac
done
if [ "$build" = 1 ]; then
  echo "launch.sh: building (cargo build --release --locked ${bins[*]}) ..." >&2
  if ! cargo build --release --locked "${bins[@]}"; then
    echo "launch.sh: the build failed" >&2
    exit 1
  fi
fi
exec "${CARGO_TARGET_DIR:-$root/target}/release/quadsim" run "${args[@]}"
