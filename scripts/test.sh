#!/usr/bin/env bash
# The README's test command: on a fresh machine with a Rust toolchain it provisions what the
# tests need (scripts/provision.sh: system tools with apt-get, a Python venv with pinned
# packages), then runs `cargo test --workspace --locked` (extra arguments go to cargo test).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/phasebench-target}"
# shellcheck source=provision.sh
source scripts/provision.sh

exec cargo test --workspace --locked "$@"
