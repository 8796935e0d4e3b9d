#!/usr/bin/env bash
# The project's test command (the README's, and what .ci/run calls): builds every binary and
# benchmark in release, then runs every test of the workspace, cross-process tests included.
# Longer soaks are opt-in: see the README ("Tests").
set -euo pipefail
cd "$(dirname "$0")/.."
# The soak's load generator (stress-ng), from Debian's packages, when it is missing.
if ! command -v stress-ng >/dev/null; then
  if [ "$(id -u)" = 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq stress-ng >/dev/null
  else
    sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq stress-ng >/dev/null
  fi
fi
# ip (iproute2) makes the network namespaces of tests/tests/bridge.rs.
if ! command -v ip >/dev/null; then
  if [ "$(id -u)" = 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq iproute2 >/dev/null
  else
    sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq iproute2 >/dev/null
  fi
fi
# The independent MCAP reader of tests/validate_mcap.py and the Python controller's
# dependencies (pinned versions), then the quadsim Python package itself (non-editable: the
# tests fly the installed package, as a user would).
python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore -r tests/requirements.txt
python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore --no-deps --force-reinstall ./python
cargo build --release --locked --workspace --bins --benches
# Every test binary runs even when one fails, so that one run shows every failure.
cargo test --release --locked --workspace --no-fail-fast
