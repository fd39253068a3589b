"""`engine-mpc calibrate-ecu`: the benchmark ECU's maps, calibrated on the ESM as on a test bench.

Steady-state optimisation over speed x FQ: at each node, the SOI and VGT that give the most torque
for that fuel (= the least BSFC for that torque) with engine-out NOx <= the target and lambda >=
the smoke limit; the tables are smoothed, re-checked on the ESM, and FQ = f(speed, torque demand)
is the inverse of the steady torque at the resulting SOI/VGT maps. See docs/ecu.md.

Stages: `search` (independent per node: a coarse grid's nodes give the same optimum as the full
grid's) and `finish` (smoothing, repair, inversion, verification), so tests can check both.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from engine_common.limits import FQ_MG, NOX_LIMIT_PPM, PILOT_ADVANCE_CAD, PILOT_FQ_MG
from engine_sim_node.esm import BatchEngineModel, EngineParams

from .ecu import BenchmarkEcu
from .maps import EcuMaps, FORMAT, content_hash, default_maps_path, dump_doc

ROUND = 4   # decimals of the written tables (far below actuator resolution)


def _arange(lo: float, hi: float, step: float) -> tuple[float, ...]:
    n = int(round((hi - lo) / step))
    return tuple(round(lo + k * step, 6) for k in range(n + 1))


@dataclass(frozen=True)
class Settings:
    grid: str
    speeds_rpm: tuple[float, ...]
    fq_axis_mg: tuple[float, ...]
    soi_candidates_cad_atdc: tuple[float, ...] = _arange(-2.0, 11.0, 1.0)
    vgt_candidates_pct: tuple[float, ...] = _arange(70.0, 100.0, 5.0)
    torque_step_nm: float = 20.0
    nox_limit_ppm: float = NOX_LIMIT_PPM
    #: the optimiser aims 5 % below the limit (475 ppm), as a calibrator leaves margin for
    #: interpolation
    nox_target_ppm: float = NOX_LIMIT_PPM * (1.0 - 0.05)
    lambda_min: float = 1.4
    smoothing_passes: int = 1
    torque_tol_nm: float = 0.02
    repair_iterations: int = 8
    nox_soi_sensitivity_per_cad: float = 0.10   # d ln(NOx) / d SOI used by the repair step

    def to_doc(self) -> dict:
        d = asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}

    @classmethod
    def from_doc(cls, d: dict) -> "Settings":
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})


FULL = Settings("full", speeds_rpm=(1000.0, 1200.0, 1400.0, 1500.0, 1600.0, 1800.0, 2000.0, 2200.0),
                fq_axis_mg=_arange(10.0, 80.0, 5.0))
# every coarse node is a node of the full grid (same SOI/VGT candidates): same raw optimum there
COARSE = Settings("coarse", speeds_rpm=(1000.0, 1500.0, 2200.0), fq_axis_mg=_arange(10.0, 80.0, 10.0),
                  torque_step_nm=40.0)


def _esm():
    return BatchEngineModel, EngineParams


def esm_identity() -> str:
    _, EngineParams = _esm()
    text = json.dumps(EngineParams().to_dict(), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def steady(fq, soi, vgt, speed) -> dict:
    """ESM steady state at arrays of commands: engine-out (settled) values."""
    BatchEngineModel, _ = _esm()
    fq = np.asarray(fq, float).ravel()
    out, _, conv = BatchEngineModel(fq.size).steady_state_with_state(
        fq, np.asarray(soi, float).ravel(), np.asarray(vgt, float).ravel(),
        np.asarray(speed, float).ravel())
    return dict(torque_nm=np.asarray(out.torque_nm, float), nox_ppm=np.asarray(out.nox_cyl_ppm, float),
                air_lambda=np.asarray(out.air_lambda, float),
                bsfc_g_per_kwh=np.asarray(out.bsfc_g_per_kwh, float),
                t_man_k=np.asarray(out.t_man_k, float), p_man_pa=np.asarray(out.p_man_pa, float),
                converged=np.asarray(conv, bool))


# ------------------------------------------------------------------------------------------------
# stage 1: per-node search
# ------------------------------------------------------------------------------------------------
@dataclass
class Raw:
    """Optimum per (speed, FQ) node, arrays of shape (n_speed, n_fq)."""

    soi: np.ndarray
    vgt: np.ndarray
    feasible: np.ndarray
    torque_nm: np.ndarray
    nox_ppm: np.ndarray
    bsfc_g_per_kwh: np.ndarray
    lambda_ok: np.ndarray          # the chosen setting meets the smoke limit
    points: int = 0

    def to_doc(self) -> dict:
        r = lambda a: np.round(a, ROUND).tolist()
        return {"soi_cad_atdc": r(self.soi), "vgt_pct": r(self.vgt),
                "feasible": self.feasible.astype(bool).tolist(), "torque_nm": r(self.torque_nm),
                "nox_ppm": r(self.nox_ppm), "bsfc_g_per_kwh": r(self.bsfc_g_per_kwh),
                "lambda_ok": self.lambda_ok.astype(bool).tolist()}

    @classmethod
    def from_doc(cls, d: dict) -> "Raw":
        a = lambda k: np.array(d[k], dtype=float)
        return cls(a("soi_cad_atdc"), a("vgt_pct"), np.array(d["feasible"], dtype=bool),
                   a("torque_nm"), a("nox_ppm"), a("bsfc_g_per_kwh"),
                   np.array(d["lambda_ok"], dtype=bool))


def _best_at_node(s: Settings, soi_c: np.ndarray, vgt_c: np.ndarray, tq, nox, lam, bsfc, conv):
    """Best (soi, vgt) at one (speed, FQ) node from its SOI x VGT sweep (arrays (n_vgt, n_soi)).

    Candidates: the swept points, plus on each VGT line the SOI where NOx crosses the target
    (log-linear between neighbours; torque and lambda linear there). Max torque wins."""
    target, lam_min = s.nox_target_ppm, s.lambda_min
    cands = []   # (torque, soi, vgt, nox, bsfc)
    for v in range(len(vgt_c)):
        for k in range(len(soi_c)):
            if conv[v, k] and nox[v, k] <= target and lam[v, k] >= lam_min:
                cands.append((tq[v, k], soi_c[k], vgt_c[v], nox[v, k], bsfc[v, k]))
            if k + 1 < len(soi_c) and conv[v, k] and conv[v, k + 1] \
                    and nox[v, k] > target >= nox[v, k + 1] > 0:
                t = (np.log(target) - np.log(nox[v, k])) / (np.log(nox[v, k + 1]) - np.log(nox[v, k]))
                lam_t = lam[v, k] + t * (lam[v, k + 1] - lam[v, k])
                if lam_t >= lam_min:
                    cands.append((tq[v, k] + t * (tq[v, k + 1] - tq[v, k]),
                                  soi_c[k] + t * (soi_c[k + 1] - soi_c[k]), vgt_c[v], target,
                                  bsfc[v, k] + t * (bsfc[v, k + 1] - bsfc[v, k])))
    if cands:
        best = max(cands, key=lambda c: c[0])
        return best[1], best[2], True, True, best[0], best[3], best[4]
    # no setting meets the limits: the least-NOx one among those meeting lambda (else most air)
    ok = conv & (lam >= lam_min)
    if ok.any():
        v, k = np.unravel_index(np.argmin(np.where(ok, nox, np.inf)), nox.shape)
    else:
        v, k = np.unravel_index(np.argmax(np.where(conv, lam, -np.inf)), lam.shape)
    return soi_c[k], vgt_c[v], False, bool(ok.any()), tq[v, k], nox[v, k], bsfc[v, k]


def search(s: Settings, log=print) -> Raw:
    soi_c = np.array(s.soi_candidates_cad_atdc)
    vgt_c = np.array(s.vgt_candidates_pct)
    fqs = np.array(s.fq_axis_mg)
    shape = (len(s.speeds_rpm), len(fqs))
    out = {k: np.zeros(shape) for k in ("soi", "vgt", "torque_nm", "nox_ppm", "bsfc_g_per_kwh")}
    feasible = np.zeros(shape, dtype=bool)
    lambda_ok = np.zeros(shape, dtype=bool)
    points = 0
    for i, n in enumerate(s.speeds_rpm):
        t0 = time.perf_counter()
        F, V, S = np.meshgrid(fqs, vgt_c, soi_c, indexing="ij")
        r = steady(F, S, V, np.full(F.size, n))
        points += F.size
        g = {k: v.reshape(F.shape) for k, v in r.items()}
        for j in range(len(fqs)):
            soi, vgt, ok, lam_ok, tq, nox, bsfc = _best_at_node(
                s, soi_c, vgt_c, g["torque_nm"][j], g["nox_ppm"][j], g["air_lambda"][j],
                g["bsfc_g_per_kwh"][j], g["converged"][j])
            out["soi"][i, j], out["vgt"][i, j], feasible[i, j] = soi, vgt, ok
            lambda_ok[i, j] = lam_ok
            out["torque_nm"][i, j], out["nox_ppm"][i, j], out["bsfc_g_per_kwh"][i, j] = tq, nox, bsfc
        log(f"  search {n:6.0f} rpm: {F.size} steady states in {time.perf_counter() - t0:5.1f} s, "
            f"{int(feasible[i].sum())}/{len(fqs)} FQ nodes feasible")
    return Raw(out["soi"], out["vgt"], feasible, out["torque_nm"], out["nox_ppm"],
               out["bsfc_g_per_kwh"], lambda_ok, points)


# ------------------------------------------------------------------------------------------------
# stage 2: smoothing, repair on the ESM, inversion of the steady torque, verification
# ------------------------------------------------------------------------------------------------
def full_load_index(feasible: np.ndarray) -> np.ndarray:
    """Per speed: the last FQ node of the feasible run that starts at the lowest FQ (-1: none)."""
    idx = np.full(feasible.shape[0], -1)
    for i, row in enumerate(feasible):
        j = 0
        while j < len(row) and row[j]:
            j += 1
        idx[i] = j - 1
    return idx


def smooth(table: np.ndarray, mask: np.ndarray, passes: int) -> np.ndarray:
    """[1 2 1] x [1 2 1] / 16 kernel over the masked cells only (normalised by the weights that
    fall inside the mask); cells outside the mask keep their values."""
    t = table.astype(float).copy()
    k = np.array([1.0, 2.0, 1.0])
    w2 = np.outer(k, k)
    for _ in range(passes):
        src = t.copy()
        for i, j in zip(*np.nonzero(mask)):
            num = den = 0.0
            for di in (-1, 0, 1):
                for dj in (-1, 0, 1):
                    a, b = i + di, j + dj
                    if 0 <= a < t.shape[0] and 0 <= b < t.shape[1] and mask[a, b]:
                        num += w2[di + 1, dj + 1] * src[a, b]
                        den += w2[di + 1, dj + 1]
            t[i, j] = num / den
    return t


def _interp_row(fq_axis: np.ndarray, row: np.ndarray, fq: np.ndarray) -> np.ndarray:
    return np.interp(fq, fq_axis, row)


def finish(raw: Raw, s: Settings, log=print) -> dict:
    speeds = np.array(s.speeds_rpm)
    fqs = np.array(s.fq_axis_mg)
    ns, nf = len(speeds), len(fqs)
    N = np.repeat(speeds[:, None], nf, axis=1)
    Fq = np.repeat(fqs[None, :], ns, axis=0)
    cols = np.arange(nf)[None, :]
    # zone A (NOx-calibrated): the feasible run from the lowest FQ; zone B (NOx-limited, up to the
    # smoke limit): the least-NOx settings that still meet lambda. Each zone is smoothed alone.
    fl_nox = full_load_index(raw.feasible)
    fl = full_load_index(raw.feasible | raw.lambda_ok)
    zone_a = cols <= fl_nox[:, None]
    zone_b = (cols > fl_nox[:, None]) & (cols <= fl[:, None])
    soi = np.round(smooth(smooth(raw.soi, zone_a, s.smoothing_passes), zone_b, s.smoothing_passes),
                   ROUND)
    vgt = np.round(smooth(smooth(raw.vgt, zone_a, s.smoothing_passes), zone_b, s.smoothing_passes),
                   ROUND)

    # repair: the smoothed settings must still meet the limits on the ESM at every node; where
    # retarding SOI to its limit is not enough, the node goes back to its unsmoothed optimum
    target, lam_min = s.nox_target_ppm, s.lambda_min
    repaired = 0
    reverted = np.zeros_like(zone_a)
    for it in range(s.repair_iterations + 1):
        r = steady(Fq, soi, vgt, N)
        res = {k: v.reshape(ns, nf) for k, v in r.items()}
        bad_nox = zone_a & (res["nox_ppm"] > target * 1.001)
        bad_lam = (zone_a | zone_b) & (res["air_lambda"] < lam_min)
        if not (bad_nox.any() or bad_lam.any()) or it == s.repair_iterations:
            break
        revert = bad_nox & (soi >= 11.0 - 1e-9) & ~reverted
        step = np.log(np.maximum(res["nox_ppm"], 1.0) / target) / s.nox_soi_sensitivity_per_cad
        soi = np.where(bad_nox, np.round(np.minimum(soi + np.clip(step, 0.05, 3.0), 11.0), ROUND), soi)
        vgt = np.where(bad_lam, np.minimum(vgt + 5.0, 100.0), vgt)
        soi = np.where(revert, np.round(raw.soi, ROUND), soi)
        vgt = np.where(revert, np.round(raw.vgt, ROUND), vgt)
        reverted |= revert
        repaired += int(bad_nox.sum() + bad_lam.sum())
    # a node that could not be repaired ends its zone
    lam_ok = (res["air_lambda"] >= lam_min) & res["converged"]
    nox_ok = (res["nox_ppm"] <= s.nox_limit_ppm) & lam_ok
    fl_nox = np.minimum(fl_nox, full_load_index(nox_ok & zone_a))
    fl = np.minimum(fl, full_load_index(lam_ok & (zone_a | zone_b)))
    fl_nox = np.minimum(fl_nox, fl)
    fmt = lambda idx: ", ".join(f"{fqs[j]:g}" if j >= 0 else "-" for j in idx)
    log(f"  smoothing {s.smoothing_passes} pass(es), {repaired} repair step(s), "
        f"{int(reverted.sum())} node(s) back to the raw optimum")
    log(f"  NOx-calibrated up to FQ {fmt(fl_nox)} mg; full load (lambda/FQ limit) {fmt(fl)} mg")

    # FQ = f(speed, torque demand): invert the steady torque along each speed's FQ axis
    g = res["torque_nm"]
    t_min = np.array([g[i, 0] for i in range(ns)])
    t_fl = np.array([g[i, max(fl[i], 0)] for i in range(ns)])
    t_nox = np.array([g[i, max(fl_nox[i], 0)] for i in range(ns)])
    step_t = s.torque_step_nm
    t_axis = np.arange(step_t * np.floor(t_min.min() / step_t),
                       step_t * np.ceil(t_fl.max() / step_t) + 0.5 * step_t, step_t)
    fq_map = np.zeros((ns, len(t_axis)))
    todo = []   # (i, j, fa, ga, fb, gb)
    for i in range(ns):
        top = max(fl[i], 0)
        for j, T in enumerate(t_axis):
            if T <= g[i, 0] or top == 0:
                fq_map[i, j] = fqs[0]
            elif T >= g[i, top]:
                fq_map[i, j] = fqs[top]
            else:
                k = next(k for k in range(top) if g[i, k] <= T < g[i, k + 1])
                todo.append([i, j, fqs[k], g[i, k], fqs[k + 1], g[i, k + 1], 0])
    n_eval = 0
    for _ in range(30):
        if not todo:
            break
        fq_try = []
        for i, j, fa, ga, fb, gb, side in todo:
            fq_try.append(fa + (t_axis[j] - ga) * (fb - fa) / (gb - ga))
        fq_try = np.round(np.array(fq_try), ROUND)
        ii = np.array([t[0] for t in todo])
        soi_t = np.array([_interp_row(fqs, soi[i], f) for i, f in zip(ii, fq_try)])
        vgt_t = np.array([_interp_row(fqs, vgt[i], f) for i, f in zip(ii, fq_try)])
        tq = steady(fq_try, soi_t, vgt_t, speeds[ii])["torque_nm"]
        n_eval += len(todo)
        left = []
        for t, f, q in zip(todo, fq_try, tq):
            i, j, fa, ga, fb, gb, side = t
            T = t_axis[j]
            fq_map[i, j] = f
            if abs(q - T) <= s.torque_tol_nm or fb - fa < 2e-4:
                continue
            # Illinois variant of regula falsi: halve the stale end's residual so both ends move
            if q < T:
                fa, ga = f, q
                if side == -1:
                    gb = T + 0.5 * (gb - T)
                side = -1
            else:
                fb, gb = f, q
                if side == 1:
                    ga = T + 0.5 * (ga - T)
                side = 1
            left.append([i, j, fa, ga, fb, gb, side])
        todo = left
    if todo:
        log(f"  warning: {len(todo)} torque node(s) did not reach {s.torque_tol_nm} N m")
    log(f"  torque inversion: {len(t_axis)} demand nodes per speed, {n_eval} steady states")

    r2 = lambda a: np.round(np.asarray(a, float), ROUND).tolist()
    ax = lambda a: [float(v) for v in a]
    table = lambda name, y, v: {"x_name": "speed_rpm", "y_name": name[0], "unit": name[1],
                                "x": ax(speeds), "y": ax(y), "values": r2(v)}
    doc = {
        "format": FORMAT,
        "generated_by": "engine-mpc calibrate-ecu" + (" --coarse" if s.grid == "coarse" else ""),
        "esm_params_sha256": esm_identity(),
        "objective": "per (speed, FQ) node: max steady torque (= min BSFC for the torque) over "
                     "SOI x VGT; FQ map = inverse of the steady torque at the SOI/VGT maps",
        "constraints": {"nox_limit_ppm": s.nox_limit_ppm, "nox_target_ppm": s.nox_target_ppm,
                        "lambda_min": s.lambda_min,
                        "pilot": f"{PILOT_FQ_MG:g} mg, {PILOT_ADVANCE_CAD:g} CAD before the main"},
        "settings": s.to_doc(),
        "full_load": {"speed_rpm": ax(speeds),
                      "fq_mg": r2([fqs[max(j, 0)] for j in fl]),
                      "torque_nm": r2(t_fl)},
        "min_load": {"speed_rpm": ax(speeds), "fq_mg": float(FQ_MG.lo), "torque_nm": r2(t_min)},
        # above this torque the NOx limit cannot be met within the actuator box: the maps hold the
        # least-NOx settings that meet lambda (production ECUs deliver the torque; see docs/ecu.md)
        "nox_limited_above": {"speed_rpm": ax(speeds),
                              "fq_mg": r2([fqs[max(j, 0)] for j in fl_nox]),
                              "torque_nm": r2(t_nox)},
        "maps": {
            "fq_mg": table(("torque_demand_nm", "mg/cycle/cyl"), t_axis, fq_map),
            "soi_cad_atdc": table(("fq_mg", "CAD aTDC"), fqs, soi),
            "vgt_pct": table(("fq_mg", "%"), fqs, vgt),
            "t_man_ref_k": table(("fq_mg", "K"), fqs, res["t_man_k"]),
        },
        "steady_state_at_nodes": {k: r2(res[k]) for k in ("torque_nm", "nox_ppm", "air_lambda",
                                                          "bsfc_g_per_kwh", "p_man_pa")},
        "raw_optimum": raw.to_doc(),
    }
    doc["hash"] = content_hash(doc)
    maps = EcuMaps.from_doc(doc, "calibration result")
    v = verify(maps)
    log("  verification: " + summary_line(v))
    doc["verification"] = v
    doc["hash"] = content_hash(doc)
    return doc


# ------------------------------------------------------------------------------------------------
# verification: ESM steady state at the ECU's own commands
# ------------------------------------------------------------------------------------------------
def envelope_points(maps: EcuMaps, zone: str = "nox") -> tuple[list, list]:
    """Grid nodes (speed, torque demand) inside each speed's range, and the centres of the cells
    whose four corners are inside it. zone "nox": from the FQ = 10 mg torque up to where the NOx
    limit stops being attainable; "limited": from there up to full load (lambda/FQ limit)."""
    doc = maps.doc
    speeds, t_axis = maps.fq.x, maps.fq.y
    lo_key, hi_key = {"nox": ("min_load", "nox_limited_above"),
                      "limited": ("nox_limited_above", "full_load")}[zone]
    t_lo = dict(zip(doc[lo_key]["speed_rpm"], doc[lo_key]["torque_nm"]))
    t_hi = dict(zip(doc[hi_key]["speed_rpm"], doc[hi_key]["torque_nm"]))
    if zone == "limited":   # strictly above the NOx-calibrated range
        t_lo = {n: t + 1e-6 for n, t in t_lo.items()}
    inside = lambda n, T: t_lo[n] <= T <= t_hi[n]
    nodes = [(n, T) for n in speeds for T in t_axis if inside(n, T)]
    centres = []
    for a in range(len(speeds) - 1):
        for b in range(len(t_axis) - 1):
            corners = [(speeds[a + p], t_axis[b + q]) for p in (0, 1) for q in (0, 1)]
            if all(inside(*c) for c in corners):
                centres.append((0.5 * (speeds[a] + speeds[a + 1]), 0.5 * (t_axis[b] + t_axis[b + 1])))
    return nodes, centres


def evaluate(maps: EcuMaps, points: list) -> dict:
    ecu = BenchmarkEcu(maps)
    cmds = np.array([ecu.command(n, T) for n, T in points])
    n = np.array([p[0] for p in points])
    T = np.array([p[1] for p in points])
    r = steady(cmds[:, 0], cmds[:, 1], cmds[:, 2], n)
    r.update(speed_rpm=n, torque_demand_nm=T, fq_mg=cmds[:, 0], soi_cad_atdc=cmds[:, 1],
             vgt_pct=cmds[:, 2], torque_err_pct=100.0 * np.abs(r["torque_nm"] - T) / T)
    return r


def verify(maps: EcuMaps) -> dict:
    nodes, centres = envelope_points(maps, "nox")
    lim_nodes, _ = envelope_points(maps, "limited")
    out = {}
    for name, pts in (("grid_nodes", nodes), ("cell_centres", centres),
                      ("nox_limited_grid_nodes", lim_nodes)):
        if not pts:
            out[name] = {"points": 0}
            continue
        r = evaluate(maps, pts)
        out[name] = {"points": len(pts),
                     "torque_err_pct_max": round(float(r["torque_err_pct"].max()), 4),
                     "torque_err_pct_mean": round(float(r["torque_err_pct"].mean()), 4),
                     "nox_ppm_max": round(float(r["nox_ppm"].max()), 2),
                     "nox_ppm_mean": round(float(r["nox_ppm"].mean()), 2),
                     "air_lambda_min": round(float(r["air_lambda"].min()), 4),
                     "bsfc_g_per_kwh_mean": round(float(r["bsfc_g_per_kwh"].mean()), 2)}
    return out


def summary_line(v: dict) -> str:
    parts = []
    for name in ("grid_nodes", "cell_centres", "nox_limited_grid_nodes"):
        g = v[name]
        if g["points"]:
            parts.append(f"{name.replace('_', ' ')} ({g['points']}): torque err max "
                         f"{g['torque_err_pct_max']:.3f} %, NOx max {g['nox_ppm_max']:.1f} ppm, "
                         f"lambda min {g['air_lambda_min']:.2f}")
    return "; ".join(parts)


def calibrate(s: Settings, log=print) -> dict:
    # finish from the optimum as the file records it (rounded), so that re-running finish on a
    # committed file reproduces it exactly
    raw = Raw.from_doc(search(s, log).to_doc())
    return finish(raw, s, log)


# ------------------------------------------------------------------------------------------------
# pictures
# ------------------------------------------------------------------------------------------------
def write_pngs(doc: dict, folder: Path) -> list[Path]:
    # matplotlib is optional and slow to import: only where a figure is drawn
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    folder.mkdir(parents=True, exist_ok=True)
    fl = doc["full_load"]
    titles = {"fq_mg": "FQ [mg/cycle/cyl] = f(speed, torque demand)",
              "soi_cad_atdc": "main SOI [CAD aTDC] = f(speed, FQ)",
              "vgt_pct": "VGT rate [%] = f(speed, FQ)"}
    paths = []
    for name, title in titles.items():
        t = doc["maps"][name]
        x, y, v = np.array(t["x"]), np.array(t["y"]), np.array(t["values"])
        fig, ax = plt.subplots(figsize=(7.5, 5.0), dpi=110)
        X, Y = np.meshgrid(x, y, indexing="ij")
        cs = ax.contourf(X, Y, v, levels=16, cmap="viridis")
        ax.contour(X, Y, v, levels=16, colors="k", linewidths=0.3)
        ax.plot(X.ravel(), Y.ravel(), "k.", ms=2)
        fig.colorbar(cs, ax=ax, label=t["unit"])
        nl = doc["nox_limited_above"]
        if name == "fq_mg":
            ax.plot(fl["speed_rpm"], fl["torque_nm"], "r-", lw=2, label="full load (lambda/FQ)")
            ax.plot(nl["speed_rpm"], nl["torque_nm"], color="orange", ls="--", lw=2,
                    label="NOx <= 500 ppm attainable below")
            ax.plot(doc["min_load"]["speed_rpm"], doc["min_load"]["torque_nm"], "w--", lw=1.5,
                    label="FQ = 10 mg")
        else:
            ax.plot(fl["speed_rpm"], fl["fq_mg"], "r-", lw=2, label="full-load FQ")
            ax.plot(nl["speed_rpm"], nl["fq_mg"], color="orange", ls="--", lw=2,
                    label="NOx <= 500 ppm attainable below")
        ax.legend(loc="lower right", fontsize=8, framealpha=0.85)
        ax.set_xlabel("engine speed [rpm]")
        ax.set_ylabel(f"{t['y_name']}")
        ax.set_title(f"{title}\ncalibration {doc['hash']}", fontsize=10)
        fig.tight_layout()
        p = folder / f"{name}.png"
        fig.savefig(p)
        plt.close(fig)
        paths.append(p)
    return paths


def _repo_docs() -> Path | None:
    """docs/ecu of the workspace it runs in (the repository root), if it has docs/."""
    return Path("docs") / "ecu" if Path("docs").is_dir() else None


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="engine-mpc calibrate-ecu",
        description="Calibrate the benchmark ECU's feed-forward maps on the ESM (steady-state "
                    "optimisation: min BSFC at the demanded torque, NOx <= 500 ppm, lambda >= 1.4) "
                    "and write them as YAML (plus a PNG of each map).")
    ap.add_argument("--out", metavar="FILE", default=None,
                    help="map file to write (default: the committed maps of benchmark_ecu_node; "
                         "with --coarse: ecu_maps_coarse.yaml)")
    ap.add_argument("--coarse", action="store_true",
                    help="coarse grid (3 speeds x 8 FQ nodes, a subset of the full grid) for tests")
    ap.add_argument("--png-dir", metavar="DIR", default=None,
                    help="folder of the map PNGs (default: ./docs/ecu for the full grid when "
                         "./docs exists, none for --coarse)")
    ap.add_argument("--no-png", action="store_true", help="write no PNGs")
    return ap


def main(argv: list[str] | None = None) -> int:
    """calibrate the benchmark ECU's feed-forward maps on the ESM"""
    args = build_parser().parse_args(argv)
    s = COARSE if args.coarse else FULL
    out = Path(args.out) if args.out else (Path("ecu_maps_coarse.yaml") if args.coarse
                                           else default_maps_path())
    t0 = time.perf_counter()
    print(f"calibrating the benchmark ECU on the ESM ({s.grid} grid: {len(s.speeds_rpm)} speeds x "
          f"{len(s.fq_axis_mg)} FQ nodes x {len(s.soi_candidates_cad_atdc)} SOI x "
          f"{len(s.vgt_candidates_pct)} VGT)", flush=True)
    doc = calibrate(s, log=lambda m: print(m, flush=True))
    dump_doc(doc, out)
    print(f"wrote {out} (calibration {doc['hash']}) in {time.perf_counter() - t0:.1f} s")
    png_dir = Path(args.png_dir) if args.png_dir else (None if args.coarse else _repo_docs())
    if png_dir is not None and not args.no_png:
        for p in write_pngs(doc, png_dir):
            print(f"wrote {p}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
