#!/usr/bin/env bash
# The main job: set up if needed, then run it.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
echo "[main] the closed-loop controller comparison is not built yet: running the plant demo" >&2
exec "$ROOT/.venv/bin/engine-mpc" demo "$@"
