#!/usr/bin/env bash
# The project's test command (the README's, and what .ci/run calls): builds every binary and
# benchmark in release, then runs every test of the workspace, cross-process tests included.
# Longer soaks are opt-in: see the README ("Tests").
set -euo pipefail
cd "$(dirname "$0")/.."
# The independent MCAP reader of tests/validate_mcap.py (pinned versions).
python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore -r tests/requirements.txt
cargo build --release --locked --workspace --bins --benches
cargo test --release --locked --workspace
