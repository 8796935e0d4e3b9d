#!/usr/bin/env bash
# quadsim's launch script: builds what a run needs in release (cargo's own progress shown),
# then hands every option to `quadsim run`, which starts, supervises and summarises the run
# (./launch.sh --help, or target/release/quadsim run --help). --no-build skips the build.
set -euo pipefail
root=$(cd "$(dirname "$0")" && pwd)
cd "$root"
quadsim="${CARGO_TARGET_DIR:-$root/target}/release/quadsim"
build=1
args=()
for a in "$@"; do
  case "$a" in
    --no-build) build=0 ;;
    *) args+=("$a") ;;
  esac
done
cargo_build() {
  echo "launch.sh: building (cargo build --release --locked $*) ..." >&2
  if ! cargo build --release --locked "$@"; then
    echo "launch.sh: the build failed" >&2
    exit 1
  fi
}
if [ "$build" = 1 ]; then
  # The front command first; it names the processes this run needs (the options and the
  # scenario's [launch] table decide: the bridge, i.e. Zenoh, only for a run across hosts).
  cargo_build --bin quadsim
  bins=()
  if needs=$("$quadsim" run --list-binaries "${args[@]}" 2>/dev/null); then
    while read -r word name; do
      [ "$word" = needs ] && bins+=(--bin "$name")
    done <<<"$needs"
  fi
  # Bad options: quadsim run below names them.
  [ "${#bins[@]}" -gt 0 ] && cargo_build "${bins[@]}"
fi
exec "$quadsim" run "${args[@]}"
