#!/usr/bin/env bash
# Set up if needed, then run the whole test suite, in two passes:
#   1. every test not marked `wallclock`, two at a time (pytest-xdist): most of a graph test is
#      start-up, discovery and waiting, and each test has ROS domains of its own (conftest.py);
#   2. the `wallclock` tests (real time, rates, deadlines) alone, so that no other graph takes
#      the CPU they measure.
# Arguments go to both passes (-q, -k EXPR, a path, ...). ENGINE_MPC_TEST_JOBS=1 runs pass 1
# one test at a time. Exit: 0 when every test passed, 5 when neither pass collected a test,
# else pytest's code.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh" || exit $?
cd "$ROOT"
PY="$ROOT/.venv/bin/python"
JOBS="${ENGINE_MPC_TEST_JOBS:-2}"
if [ "$JOBS" -gt 1 ]; then
  par=(-n "$JOBS" --dist load)
else
  par=()
fi
"$PY" -m pytest tests -m "not wallclock" "${par[@]}" "$@"
rc1=$?
"$PY" -m pytest tests -m wallclock "$@"
rc2=$?
if [ "$rc1" -eq 5 ] && [ "$rc2" -eq 5 ]; then
  exit 5                                  # nothing collected at all
fi
for rc in "$rc1" "$rc2"; do               # a pass that collected nothing is not a failure
  if [ "$rc" -ne 0 ] && [ "$rc" -ne 5 ]; then
    exit "$rc"
  fi
done
exit 0
