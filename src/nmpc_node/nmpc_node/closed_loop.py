"""Closed loop of the pure cores (no DDS): ESM plant, LSTM estimator, NMPC (with the node's
fault policy, `controller.NmpcController`), for benchmarks, tuning and tests. The cycle
convention is the graph's: command k+1 answers measurement k and reference k+1."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from engine_common.limits import CONTROLLER_SAFE_COMMAND
from engine_sim_node.esm import EngineModel
from engine_sim_node.reference import Profile, ReferencePlayer

from engine_lstm.artifact import Artifact
from engine_lstm.clstm import model_form

from .config import NmpcConfig
from .controller import NmpcController
from .estimator import LstmEstimator
from .core import NmpcCore


@dataclass
class LoopLog:
    torque_ref: list = field(default_factory=list)
    torque: list = field(default_factory=list)
    nox: list = field(default_factory=list)
    p_man: list = field(default_factory=list)
    u: list = field(default_factory=list)
    solve_ms: list = field(default_factory=list)
    iterations: list = field(default_factory=list)
    status: list = field(default_factory=list)
    label: list = field(default_factory=list)     # the NMPC's command (= u unless driven)
    held: list = field(default_factory=list)      # the NMPC held (no usable answer)
    meas: list = field(default_factory=list)      # (torque, NOx, P_man) of measurement k1 - 1
    speed: list = field(default_factory=list)     # reference k1's speed

    def arrays(self) -> dict:
        return {k: np.asarray(v) for k, v in self.__dict__.items()}


class NmpcLoop:
    """Steps plant, estimator and controller; `on_cycle` may look at every solve."""

    def __init__(self, art: Artifact, cfg: NmpcConfig, profile: Profile,
                 initial=(40.0, 4.0, 85.0), safe=CONTROLLER_SAFE_COMMAND):
        self.art, self.cfg, self.profile = art, cfg, profile
        self.player = ReferencePlayer(profile, preview=cfg.horizon - 1)
        self.plant = EngineModel()
        self.est = LstmEstimator(model_form(art))
        self.ctrl = NmpcController(NmpcCore(art, cfg), safe)
        self.initial = np.asarray(initial, float)

    @property
    def core(self) -> NmpcCore:
        return self.ctrl.core

    def problem(self, k1: int, meas_state, u_prev):
        """Inputs of the OCP for command k1: (x, u_prev, torque_ref, bias, speeds), as the node
        reads them from the reference and its preview."""
        torque, speed, _, preview = self.player.at(k1)
        t_ref = [torque] + (preview if self.cfg.use_preview else [])
        speeds = [speed] + (self.player.speed_preview(k1) if self.cfg.use_preview else [])
        return meas_state.x, u_prev, t_ref, meas_state.bias, speeds

    def run(self, cycles: int | None = None, on_cycle=None, drive=None) -> LoopLog:
        """drive(k1, measurement k1 - 1, torque_ref k1, speed k1) -> command k1: another
        controller drives the plant and the NMPC only answers, from the estimator's state of
        that run (its answers are the log's `label`: DAgger's teacher)."""
        log = LoopLog()
        n = self.profile.cycles if cycles is None else min(cycles, self.profile.cycles)
        speed0 = float(self.profile.speed_rpm[0])
        out = self.plant.reset(*self.initial, speed0)
        u = self.initial.copy()
        est = self.est.update(0, u, speed0, (out.torque_nm, out.p_man_pa, out.nox_ppm))
        for k1 in range(1, n + 1):
            applied = None if k1 == 1 else u     # as the node reads it from measurement k1 - 1
            u_prev = self.ctrl.last_good if applied is None else applied
            x, _, t_ref, bias, speed = self.problem(k1, est, u_prev)
            d = self.ctrl.step(k1, x, t_ref, bias, speed, est.refused, est.reason,
                               applied=applied)
            if on_cycle is not None:
                on_cycle(k1, (x, u_prev, t_ref, bias, speed), d.solve)
            log.meas.append((out.torque_nm, out.nox_ppm, out.p_man_pa))
            log.speed.append(speed[0])
            log.label.append(np.array(d.u))
            log.held.append(bool(d.held))
            u = d.u if drive is None else np.asarray(drive(k1, out, t_ref[0], speed[0]), float)
            out = self.plant.step(*u, speed[0])
            est = self.est.update(k1, u, speed[0], (out.torque_nm, out.p_man_pa, out.nox_ppm))
            log.torque_ref.append(t_ref[0])
            log.torque.append(out.torque_nm)
            log.nox.append(out.nox_ppm)
            log.p_man.append(out.p_man_pa)
            log.u.append(np.array(u))
            log.solve_ms.append(d.solve_time_ms)
            log.iterations.append(d.result.iterations if d.result else 0)
            log.status.append(d.result.status if d.result else "held")
        return log
