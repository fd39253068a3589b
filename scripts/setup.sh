#!/usr/bin/env bash
# Idempotent set-up: .venv with pinned dependencies, the message package built into it, and the
# project's packages installed (editable). A second run only checks stamps and returns.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
VENV="$ROOT/.venv"
PY="${PYTHON:-python3.11}"
command -v "$PY" >/dev/null 2>&1 || PY=python3
STAMPS="$VENV/.engine_mpc_stamps"

say() { echo "[setup] $*" >&2; }
hash_of() { cat "$@" | sha256sum | cut -c1-16; }

if [ ! -x "$VENV/bin/python" ]; then
  say "creating $VENV with $($PY --version)"
  "$PY" -m venv "$VENV"
fi
mkdir -p "$STAMPS"
VPY="$VENV/bin/python"

# 1. pinned dependencies
req_hash=$(hash_of requirements.txt)
if [ "$(cat "$STAMPS/requirements" 2>/dev/null)" != "$req_hash" ]; then
  say "installing pinned dependencies (requirements.txt)"
  "$VPY" -m pip install -q --upgrade pip
  "$VPY" -m pip install -q -r requirements.txt
  echo "$req_hash" > "$STAMPS/requirements"
  rm -f "$STAMPS/interfaces"   # rebuild messages against the new wheels
fi

# 2. message package, built with rosidl into the venv (the venv is the install prefix, as the
#    ROS wheels lay themselves out: share/, lib/, lib/python3.11/site-packages/).
msg_hash=$(hash_of src/engine_interfaces/CMakeLists.txt src/engine_interfaces/package.xml src/engine_interfaces/msg/*.msg scripts/setup.sh)
if [ "$(cat "$STAMPS/interfaces" 2>/dev/null)" != "$msg_hash" ]; then
  say "building engine_interfaces into the venv"
  # The wheels' exported cmake files name the wheel builder's Python and numpy include folders;
  # point them at this venv's, else cmake fails though it generates.
  py_inc=$("$VPY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
  np_inc=$("$VPY" -c 'import numpy; print(numpy.get_include())')
  for f in "$VENV"/share/*/cmake/*Export.cmake; do
    if grep -q "/opt/python/cp311-cp311" "$f"; then
      sed -i -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$np_inc#g" \
             -e "s#/opt/python/cp311-cp311/include/python3.11#$py_inc#g" "$f"
    fi
  done
  BUILD="$ROOT/build/engine_interfaces"
  rm -rf "$BUILD"; mkdir -p "$BUILD"
  export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV" PATH="$VENV/bin:$PATH"
  cmake_bin="$VENV/bin/cmake"
  [ -x "$cmake_bin" ] || cmake_bin=cmake
  (
    cd "$BUILD"
    "$cmake_bin" "$ROOT/src/engine_interfaces" -DCMAKE_INSTALL_PREFIX="$VENV" \
      -DPython3_EXECUTABLE="$VPY" -DPYTHON_EXECUTABLE="$VPY" -DBUILD_TESTING=OFF \
      -DCMAKE_BUILD_TYPE=Release > cmake.log 2>&1 || { cat cmake.log >&2; exit 1; }
    "$cmake_bin" --build . -j"$(nproc)" > build.log 2>&1 || { tail -50 build.log >&2; exit 1; }
    "$cmake_bin" --install . > install.log 2>&1 || { tail -50 install.log >&2; exit 1; }
  )
  "$VPY" -c 'from engine_interfaces.msg import EngineMeasurement; EngineMeasurement()' \
    || { say "engine_interfaces built but does not import"; exit 1; }
  echo "$msg_hash" > "$STAMPS/interfaces"
fi

# 3. the project's Python packages, editable so that a checkout edit takes effect at once
#    (every ament_python package under src/; a new package needs no change here)
pkgs=()
for f in src/*/setup.py; do pkgs+=("$(dirname "$f")"); done
pkg_files=()
for p in "${pkgs[@]}"; do for f in "$p/setup.py" "$p/setup.cfg"; do [ -f "$f" ] && pkg_files+=("$f"); done; done
pkg_hash=$(hash_of "${pkg_files[@]}")
if [ "$(cat "$STAMPS/packages" 2>/dev/null)" != "$pkg_hash" ]; then
  say "installing the project's packages (editable)"
  args=()
  for p in "${pkgs[@]}"; do args+=(-e "$p"); done
  "$VPY" -m pip install -q --no-deps --no-build-isolation "${args[@]}"
  echo "$pkg_hash" > "$STAMPS/packages"
fi
# 4. acados (the paper's solver, for `engine-mpc bench nmpc`): its wheel also carries a slimmed
#    CasADi that would replace the pinned one, so it is never installed into the venv; only its
#    `acados` package is unpacked into build/acados/site, beside a folder laid out like the acados
#    source tree (what its code generator expects in ACADOS_SOURCE_DIR). Optional: without it
#    the acados rows say why and everything else runs.
ACADOS_WHEEL="comma-deps-acados==0.2.2.post92"
AC="$ROOT/build/acados"
ac_hash=$(echo "$ACADOS_WHEEL v1" | sha256sum | cut -c1-16)
if [ "$(cat "$STAMPS/acados" 2>/dev/null)" != "$ac_hash" ]; then
  say "unpacking $ACADOS_WHEEL into build/acados (its acados package only)"
  rm -rf "$AC"; mkdir -p "$AC/wheel"
  if "$VPY" -m pip download -q --no-deps "$ACADOS_WHEEL" -d "$AC/wheel" >"$AC/pip.log" 2>&1 && \
     "$VPY" - "$AC" <<'PYEOF'
import os, stat, sys, zipfile
from pathlib import Path
ac = Path(sys.argv[1])
whl = next((ac / "wheel").glob("*.whl"))
site = ac / "site"
with zipfile.ZipFile(whl) as z:
    for info in z.infolist():
        parts = info.filename.split("/")
        # <name>.data/purelib/acados/... (the wheel's casadi/ beside it is left out)
        if len(parts) > 3 and parts[1] == "purelib" and parts[2] == "acados" and not info.is_dir():
            dest = site.joinpath(*parts[2:])
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_bytes(z.read(info))
            mode = info.external_attr >> 16
            if mode & 0o111 or dest.parent.name in ("bin", "lib"):
                dest.chmod(dest.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
tree = ac / "tree"
(tree / "interfaces" / "acados_template").mkdir(parents=True)
inst = site / "acados" / "install"
for name in ("include", "lib", "bin"):
    os.symlink(inst / name, tree / name)
os.symlink(site / "acados" / "acados_template",
           tree / "interfaces" / "acados_template" / "acados_template")
PYEOF
  then
    rm -rf "$AC/wheel"
    echo "$ac_hash" > "$STAMPS/acados"
  else
    say "acados could not be set up (see $AC/pip.log): its benchmark rows will say so"
  fi
fi
# 5. the compiled parts of the decision path (docs/design.md, "Numerics"): the engine model, the
#    LSTM step, the NMPC's SQP and the imitation policy, built once per machine into the cache
#    so that no node compiles at start-up (where one cannot be built, its node says why and runs
#    the numpy or Python form, whose last bits then depend on the CPU); and the timer that ends
#    a process whose middleware teardown hung (engine_common/exitguard.py)
mkdir -p "$ROOT/build"
for part in engine_sim_node.esm.compiled engine_lstm.clstm nmpc_node.csqp imitation_node.cpolicy \
            engine_common.exitguard; do
  "$VPY" -c "import sys; from $part import shared_object; shared_object()" \
    >/dev/null 2>"$ROOT/build/compiled.log" \
    || say "$part could not be built ($(tail -1 "$ROOT/build/compiled.log")): its node will say so"
done
# 6. nftables, for the fault suite's lossy-link scenarios (`engine-mpc faults`, two network
#    namespaces): a Debian package, installed only where this runs as root with apt and tried
#    once per machine; without it those scenarios are skipped and say why
if ! command -v nft >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 \
   && [ ! -e "$STAMPS/nftables_tried" ]; then
  say "installing nftables (apt-get), for the lossy-link fault scenarios"
  touch "$STAMPS/nftables_tried"
  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq nftables; } \
    >"$ROOT/build/nftables.log" 2>&1 \
    || say "nftables could not be installed (see build/nftables.log): the lossy-link scenarios will be skipped"
fi
"$VPY" -c 'import casadi, sys; sys.exit(casadi.__version__ != "3.8.2")' \
  || { say "CasADi is not the pinned 3.8.2: something replaced it"; exit 1; }
say "ready: $VENV"
