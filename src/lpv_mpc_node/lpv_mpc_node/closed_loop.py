"""Closed loop of the pure cores (no DDS): ESM plant, the LPV-MPC's history and bias, its QP
(with the node's fault policy), for the weight sweep, benchmarks and tests. The cycle convention
is the graph's: command k+1 answers measurement k and reference k+1."""
from __future__ import annotations

import numpy as np

from engine_common.limits import CONTROLLER_SAFE_COMMAND
from engine_common.metrics import closed_loop_summary
from engine_sim_node.esm import EngineModel
from engine_sim_node.reference import Profile, ReferencePlayer

from .core import LpvConfig, LpvController, LpvEstimator, LpvMpcCore
from .model import LpvArx


class LpvLoop:
    def __init__(self, model: LpvArx, cfg: LpvConfig, profile: Profile, initial,
                 safe=CONTROLLER_SAFE_COMMAND):
        self.cfg, self.profile = cfg, profile
        self.player = ReferencePlayer(profile, preview=cfg.horizon - 1)
        self.plant = EngineModel()
        self.est = LpvEstimator(model, cfg.bias_filter)
        self.ctrl = LpvController(LpvMpcCore(model, cfg), safe)
        self.initial = np.asarray(initial, float)

    def run(self, cycles: int | None = None) -> dict:
        """Per cycle 1..N: torque_ref, torque, nox, p_man, u (N x 3), solve_ms, held."""
        n = self.profile.cycles if cycles is None else min(cycles, self.profile.cycles)
        speed0 = float(self.profile.speed_rpm[0])
        out = self.plant.reset(*self.initial, speed0)
        u = self.initial.copy()
        hist = self.est.update(0, u, (out.torque_nm, out.p_man_pa, out.nox_ppm), speed0)
        log = {k: [] for k in ("torque_ref", "torque", "nox", "p_man", "u", "solve_ms", "held")}
        for k1 in range(1, n + 1):
            torque, speed, _, preview = self.player.at(k1)
            t_ref = [torque] + (preview if self.cfg.use_preview else [])
            d = self.ctrl.step(k1, hist, t_ref, applied=None if k1 == 1 else u)
            u = np.asarray(d.u, float)
            out = self.plant.step(*u, speed)
            hist = self.est.update(k1, u, (out.torque_nm, out.p_man_pa, out.nox_ppm), speed)
            for key, v in (("torque_ref", torque), ("torque", out.torque_nm), ("nox", out.nox_ppm),
                           ("p_man", out.p_man_pa), ("u", u), ("solve_ms", d.solve_time_ms),
                           ("held", d.held)):
                log[key].append(v)
        return {k: np.asarray(v) for k, v in log.items()}


def summary(log: dict) -> dict:
    """The project's closed-loop metrics of a pure loop's log."""
    return closed_loop_summary(log["torque"], log["torque_ref"], log["nox"], log["u"][:, 0],
                               log["solve_ms"])
