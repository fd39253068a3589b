#!/usr/bin/env bash
# Set up if needed, then run the whole test suite, in two passes:
#   1. every test not marked `wallclock`;
#   2. the `wallclock` tests (real time, rates, deadlines) alone.
# ENGINE_MPC_TEST_JOBS=2 runs pass 1 two tests at a time (pytest-xdist; each test has ROS
# domains of its own, conftest.py): about 10 min instead of 15 on a 2-core machine, but under
# that load a node starved for a second can lose its 1 s liveliness lease, and a supervised
# graph then falls back or stops in the safe state: the default, and CI, run one at a time.
# Arguments go to both passes (-q, -k EXPR, a path, ...). Exit: 0 when every test passed, 5 when
# neither pass collected a test, else pytest's code.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh" || exit $?
cd "$ROOT"
PY="$ROOT/.venv/bin/python"
JOBS="${ENGINE_MPC_TEST_JOBS:-1}"
case "$JOBS" in ''|*[!0-9]*) echo "ENGINE_MPC_TEST_JOBS must be a number, not '$JOBS'" >&2; exit 2 ;; esac
if [ "$JOBS" -gt 1 ]; then
  par=(-n "$JOBS" --dist load)
else
  par=()
fi
# the whole suite, unless the arguments name test files or folders (path or path::test)
where=(tests)
for arg in "$@"; do
  case "$arg" in -*) ;; *) if [ -e "${arg%%::*}" ]; then where=(); fi ;; esac
done
"$PY" -m pytest "${where[@]}" -m "not wallclock" "${par[@]}" "$@"
rc1=$?
case "$rc1" in 2|130) exit "$rc1" ;; esac   # interrupted (Ctrl-C) or a usage error: stop here
"$PY" -m pytest "${where[@]}" -m wallclock "$@"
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
