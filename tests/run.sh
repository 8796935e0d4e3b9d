#!/usr/bin/env bash
# The project's test command (the README's, and what .ci/run calls): builds every binary and
# benchmark in release, then runs every test of the workspace, cross-process tests included.
# Longer soaks are opt-in: see the README ("Tests").
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked --workspace --bins --benches
cargo test --release --locked --workspace
