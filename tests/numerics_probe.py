"""A short closed loop of every controller's pure core on the compiled plant, digested bit by bit:
what tests/integration/test_numerics_emulation.py runs under each emulated machine (environment
variables set before the process starts) and compares.

    python tests/numerics_probe.py [--cycles N] [--forms portable|numpy] [--arm]

prints one JSON object: {loop name: sha256 of every command and measurement, as float64 bytes}.
--forms numpy runs the numpy oracles instead (plant, LSTM step, imitation policy): their digests
are expected to move between machines, which shows that an emulated machine really differs.
--arm arms the numerics shim (tests/numerics_shim.py, LD_PRELOADed) once the modules are
imported: from there on a call of a BLAS/LAPACK or libm transcendental function ends the process
naming it, so the run proves that none is reachable from the decision path, construction
included.
"""
from __future__ import annotations

import argparse
import ctypes
import hashlib
import json
import sys

import numpy as np

from benchmark_ecu_node.ecu import BenchmarkEcu
from benchmark_ecu_node.maps import load_maps
from engine_lstm.artifact import load_artifact
from engine_lstm.clstm import model_form
from engine_sim_node.esm import OUTPUT_NAMES, EngineModel
from engine_sim_node.reference import ReferencePlayer, load
from imitation_node.core import ImitationCore
from imitation_node.policy import load_policy
from lpv_mpc_node.closed_loop import LpvLoop
from lpv_mpc_node.core import SCHEDULED
from lpv_mpc_node.model import CONTROLLER_MODEL, load_model
from nmpc_node.closed_loop import NmpcLoop
from nmpc_node.config import config_of
from nmpc_node.estimator import LstmEstimator


class Digest:
    def __init__(self):
        self.h = hashlib.sha256()

    def add(self, *values) -> None:
        self.h.update(np.asarray(values, dtype=np.float64).tobytes())

    def outputs(self, out) -> None:
        self.add(*(getattr(out, n) for n in OUTPUT_NAMES))

    def hex(self) -> str:
        return self.h.hexdigest()[:24]


def plant(forms: str) -> EngineModel:
    return EngineModel(backend="numpy" if forms == "numpy" else "compiled")


def ecu_loop(profile, cycles: int, forms: str) -> str:
    ecu, d = BenchmarkEcu(load_maps()), Digest()
    player = ReferencePlayer(profile)
    n0, t0 = float(profile.speed_rpm[0]), float(profile.torque_ref_nm[0])
    m = plant(forms)
    out = m.reset(*ecu.command(n0, t0), n0)
    d.outputs(out)
    for k1 in range(1, cycles + 1):
        t, n, _, _ = player.at(k1)
        u = ecu.command(n, t)
        out = m.step(*u, n)
        d.add(*u)
        d.outputs(out)
    return d.hex()


def nmpc_loop(controller: str, art_name: str, profile, cycles: int, forms: str) -> str:
    art = load_artifact(art_name)
    loop = NmpcLoop(art, config_of(controller), profile)   # the controller's configuration
    if forms == "numpy":
        from engine_lstm.numpy_model import NumpyLstm
        loop.plant, loop.est = plant(forms), LstmEstimator(NumpyLstm(art))
    log = loop.run(cycles)
    d = Digest()
    for u, t, x, p in zip(log.u, log.torque, log.nox, log.p_man):
        d.add(*u, t, x, p)
    return d.hex()


def lpv_loop(profile, cycles: int, forms: str) -> str:
    # the controller `lpv`'s model and configuration
    loop = LpvLoop(load_model(CONTROLLER_MODEL), SCHEDULED, profile, initial=(40.0, 4.0, 85.0))
    loop.plant = plant(forms)
    log = loop.run(cycles)
    d = Digest()
    for u, t, x in zip(log["u"], log["torque"], log["nox"]):
        d.add(*u, t, x)
    return d.hex()


def imitation_loop(policy: str, profile, cycles: int, forms: str) -> str:
    core = ImitationCore(load_policy(policy), backend="numpy" if forms == "numpy" else "compiled")
    player, d, m = ReferencePlayer(profile), Digest(), plant(forms)
    out = m.reset(40.0, 4.0, 85.0, float(profile.speed_rpm[0]))
    for k1 in range(1, cycles + 1):
        t, n, _, _ = player.at(k1)
        u = core.step(out.torque_nm, out.nox_ppm, out.p_man_pa, t, n).u
        out = m.step(*u, n)
        d.add(*u)
        d.outputs(out)
    return d.hex()


def lstm_steady(forms: str) -> str:
    """The estimator's start (the LSTM's fixed point) of both committed models."""
    d = Digest()
    for name in ("paper", "speed_aware"):
        art = load_artifact(name)
        m = model_form(art, "numpy" if forms == "numpy" else "compiled")
        u = [46.0, 2.0, 85.0] + ([1500.0] if art.arch.speed_input else [])
        x, y = m.steady_state(np.array(u))
        d.add(*x, *y)
    return d.hex()


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cycles", type=int, default=60)
    ap.add_argument("--forms", choices=("portable", "numpy"), default="portable")
    ap.add_argument("--arm", action="store_true")
    ap.add_argument("--only", default="", help="comma-separated loop names")
    a = ap.parse_args()
    if a.arm:
        ctypes.CDLL(None).numerics_shim_arm()
    n = a.cycles
    p1500, p1200 = load("paper_1500", cycles=n), load("paper_1200", cycles=n)
    # speed-varying: the random profile's speed steps, cut to a stretch with a change in it
    moving = load("random", cycles=4 * n, seed=3)
    loops = {
        "lstm_steady": lambda: lstm_steady(a.forms),
        "ecu": lambda: ecu_loop(p1200, n, a.forms),
        "lpv": lambda: lpv_loop(p1500, n, a.forms),
        "nmpc": lambda: nmpc_loop("nmpc", "paper", p1500, n, a.forms),
        "nmpc_speed": lambda: nmpc_loop("nmpc_speed", "speed_aware", moving, n, a.forms),
        "imitation": lambda: imitation_loop("paper", p1500, n, a.forms),
        "imitation_speed": lambda: imitation_loop("speed_aware", moving, n, a.forms),
    }
    only = [s for s in a.only.split(",") if s]
    out = {k: f() for k, f in loops.items() if not only or k in only}
    if a.arm:
        ctypes.CDLL(None).numerics_shim_disarm()
    json.dump(out, sys.stdout, sort_keys=True)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
