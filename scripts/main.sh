#!/usr/bin/env bash
# The main job: set up if needed, then the closed-loop comparison of the benchmark ECU, the
# LPV-MPC, the default LSTM-NMPC, the NMPC in the paper's configuration and the default's clone
# on the paper's 1500 and 1200 rpm profiles and the held-out unseen_sweep, in lockstep, one bag
# per run under bags/, then the paper's tables and figures under bags/comparison/. Extra
# arguments go to `engine-mpc run` (e.g. --cycles 300).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
cd "$ROOT"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
echo "[main] engine-mpc run: the main job's controllers on paper_1500, paper_1200 and unseen_sweep -> bags/" >&2
exec "$ROOT/.venv/bin/engine-mpc" run --profiles paper_1500,paper_1200,unseen_sweep --out bags/ --jobs 2 "$@"
