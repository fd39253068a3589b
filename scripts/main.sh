#!/usr/bin/env bash
# The main job: set up if needed, then the closed-loop comparison of the benchmark ECU, the
# LSTM-NMPC and the imitation controller (those whose committed model exists) on the paper's
# 1500 and 1200 rpm profiles, in lockstep, one bag per run under bags/, then the paper's tables
# and figures under bags/comparison/. Extra arguments go to `engine-mpc run` (e.g. --cycles 300).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
cd "$ROOT"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
echo "[main] engine-mpc run: every available controller on paper_1500 and paper_1200 -> bags/" >&2
exec "$ROOT/.venv/bin/engine-mpc" run --profiles paper_1500,paper_1200 --out bags/ --jobs 2 "$@"
