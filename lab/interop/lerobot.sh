#!/usr/bin/env bash
# LeRobot interop check (issue #25), too heavy for CI (it installs LeRobot and PyTorch, ~3 GB):
# exports a phasebench dataset with `phasebench dataset export --format lerobot`, loads it with
# LeRobot's own LeRobotDataset (pinned lerobot 0.4.4 from PyPI in a venv) and checks every
# frame's episode, phase, count and pixels against the source.
# Usage: lab/interop/lerobot.sh [DATASET [SPLIT [CODEC]]]   (default: the test fixture,
#        every split, images; CODEC av1 or h264 exports the cameras as video)
# Env: PHASEBENCH (default $CARGO_TARGET_DIR/debug/phasebench), VENV (default
#      ~/.cache/phasebench-lerobot-venv).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$here/../.."
pb="${PHASEBENCH:-${CARGO_TARGET_DIR:-$repo/target}/debug/phasebench}"
venv="${VENV:-$HOME/.cache/phasebench-lerobot-venv}"
data="${1:-$repo/tests/fixtures/counting-tiny}"
split="${2:-}"
codec="${3:-}"
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import lerobot" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q "lerobot==0.4.4"
fi
out="$(mktemp -d)/export"
trap 'rm -rf "$(dirname "$out")"' EXIT
args=("$data" "$out" --format lerobot)
[ -n "$split" ] && args+=(--split "$split")
[ -n "$codec" ] && args+=(--video "$codec")
"$pb" dataset export "${args[@]}"
HF_HUB_OFFLINE=1 "$venv/bin/python" "$here/check_lerobot.py" "$data" "$out"
