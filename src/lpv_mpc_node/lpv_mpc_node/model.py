"""The LPV model of the engine (no rclpy, no CasADi): an ARX model on measured outputs whose
coefficients are polynomials in the scheduling variables, the engine load and, in a model
scheduled on speed too, the engine speed.

    y_k = Σ_{i=1..na} A_i(ρ_k, σ_k) y_{k-i} + Σ_{j=0..nb-1} B_j(ρ_k, σ_k) u_{k-j} + c(ρ_k, σ_k)
    θ(ρ, σ) = Σ_{d=0..D} Σ_{e=0..E} θ_de ρ^d σ^e,   ρ_k = measured torque of cycle k-1,
                                                    σ_k = speed of cycle k (E = 0: load alone)

in z-scored units, y = [torque, P_man, NOx], u = [FQ, SOI, VGT] (u_k is applied in cycle k, as
for the LSTM). Identified by one linear least-squares fit on the same data set and training split
as the LSTM (docs/lpv_mpc.md says why this structure). The MPC freezes it at the current load:
`frozen(ρ)` is an LTI ARX model, and its predictions over the horizon are affine in the control
moves (`symbolic`, the CasADi form the MPC builds its QP from; `horizon`, the same in numpy),
which makes the MPC one convex QP.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

KIND = "lpv_arx"
VERSION = 1
INPUTS = ("fq_mg", "soi_cad_atdc", "vgt_pct")
OUTPUTS = ("torque_nm", "p_man_pa", "nox_ppm")
SCHEDULING = "torque_nm"       # of the previous cycle: the load, measured
# the speed where none is given: the paper's, its data set's; a load-only model ignores it
DEFAULT_SPEED_RPM = 1500.0
DEFAULT_MODEL = Path(__file__).resolve().parent / "models" / "lpv"
# scheduled on load and speed, identified over 1000-2000 rpm (the speed-aware LSTM's data set)
SPEED_MODEL = Path(__file__).resolve().parent / "models" / "lpv_speed"
# what the controller `lpv` (the main job's linear baseline) runs when no model is named: the
# scheduled one, fair off 1500 rpm too
CONTROLLER_MODEL = SPEED_MODEL


class LpvModelError(ValueError):
    """A model file or an identification refused; the message says why."""


@dataclass(frozen=True)
class Structure:
    # chosen on the validation split's 5-step predictions (docs/lpv_mpc.md, "Structure")
    na: int = 2          # output lags
    nb: int = 2          # input lags: u_k ... u_{k-nb+1}
    degree: int = 2      # of the coefficients' polynomial in the load
    ridge: float = 1e-6  # Tikhonov weight, relative to the regressors' mean square
    speed_degree: int = 0  # of their polynomial in the speed (0: scheduled on load alone)

    def __post_init__(self):
        if not (1 <= self.na <= 10 and 1 <= self.nb <= 10 and 0 <= self.degree <= 4
                and 0 <= self.speed_degree <= 3):
            raise LpvModelError(f"structure na={self.na}, nb={self.nb}, degree={self.degree}, "
                                f"speed_degree={self.speed_degree} outside na, nb in 1..10, "
                                "degree in 0..4, speed_degree in 0..3")
        if not (0 <= self.ridge < 1) or not math.isfinite(self.ridge):
            raise LpvModelError(f"ridge must lie in [0, 1), got {self.ridge}")

    @property
    def n_base(self) -> int:          # regressors before the polynomial expansion
        return 3 * self.na + 3 * self.nb + 1

    @property
    def n_sched(self) -> int:         # terms of the scheduling polynomial, ρ^d σ^e
        return (self.degree + 1) * (self.speed_degree + 1)

    @property
    def n_params(self) -> int:        # per output
        return self.n_base * self.n_sched

    def as_recorded(self) -> dict:
        """The structure as its file and hash hold it: a load-only model's as before speed
        scheduling existed, so its identity did not change."""
        d = asdict(self)
        if not self.speed_degree:
            del d["speed_degree"]
        return d

    def powers(self, rho, sigma) -> list:
        """ρ^d σ^e in the coefficients' order (d major), numbers or CasADi symbols."""
        return [rho ** d * sigma ** e if e else rho ** d
                for d in range(self.degree + 1) for e in range(self.speed_degree + 1)]


@dataclass
class LpvArx:
    structure: Structure
    u_mean: np.ndarray
    u_std: np.ndarray
    y_mean: np.ndarray
    y_std: np.ndarray
    theta: np.ndarray                 # (n_params, 3): columns torque, P_man, NOx
    training: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    # the speed's normalisation (a model scheduled on speed: its training rows')
    speed_mean: float = DEFAULT_SPEED_RPM
    speed_std: float = 1.0

    # -- scheduling and regressors -----------------------------------------------------------
    def rho(self, torque_nm) -> np.ndarray:
        """The load scheduling variable, normalised as in the fit."""
        return (np.asarray(torque_nm, float) - self.y_mean[0]) / self.y_std[0]

    def sigma(self, speed_rpm):
        """The speed scheduling variable, normalised as in the fit (0 for a load-only model,
        whatever the speed)."""
        if not self.structure.speed_degree:
            return 0.0 * speed_rpm
        return (speed_rpm - self.speed_mean) / self.speed_std

    def frozen(self, torque_nm: float, speed_rpm: float = DEFAULT_SPEED_RPM):
        """The LTI ARX model at one load (and speed), normalised units: A (na, 3, 3),
        B (nb, 3, 3), c (3,), with ỹ_k = Σ A_i ỹ_{k-i} + Σ B_j ũ_{k-j} + c."""
        s = self.structure
        r = float(self.rho(torque_nm))
        powers = np.array(s.powers(r, float(self.sigma(float(speed_rpm)))))
        coef = np.einsum("bdo,d->bo", self.theta.reshape(s.n_base, s.n_sched, 3), powers)
        A = coef[:3 * s.na].reshape(s.na, 3, 3).transpose(0, 2, 1)       # A_i[out, in]
        B = coef[3 * s.na:3 * s.na + 3 * s.nb].reshape(s.nb, 3, 3).transpose(0, 2, 1)
        return A, B, coef[-1]

    # -- prediction --------------------------------------------------------------------------
    def horizon(self, y_past, u_past, torque_nm: float, P: int, M: int,
                speed_rpm: float = DEFAULT_SPEED_RPM):
        """Predictions of the next P cycles from measured history, the model frozen at the
        load `torque_nm` (and the speed), the M moves held after the last:
        y_{k+1+i} = g[i] + G[i] @ z with
        z = [u_{k+1}, ..., u_{k+M}] (3M, physical units) for i = 0..P-1.

        y_past: (na, 3) y_k, y_{k-1}, ... (most recent first); u_past: (nb-1, 3) u_k, ...

        The numpy form, kept beside `symbolic` (the CasADi form the MPC runs) as its independent
        check: the unit tests hold the two equal and judge the QP's optimum with this one.
        """
        s = self.structure
        A, B, c = self.frozen(torque_nm, speed_rpm)
        n = 1 + 3 * M
        # each quantity as a 3 x (1 + 3M) matrix [offset | dependence on z], normalised units
        ys = [np.column_stack([(np.asarray(y, float) - self.y_mean) / self.y_std,
                               np.zeros((3, 3 * M))]) for y in y_past[:s.na]]
        us = [np.column_stack([(np.asarray(u, float) - self.u_mean) / self.u_std,
                               np.zeros((3, 3 * M))]) for u in u_past[:s.nb - 1]]
        moves = []
        for j in range(M):                 # ũ = (u - mean)/std with u = z[3j:3j+3]
            m = np.zeros((3, n))
            m[:, 0] = -self.u_mean / self.u_std
            m[:, 1 + 3 * j:4 + 3 * j] = np.diag(1.0 / self.u_std)
            moves.append(m)
        c_aug = np.zeros((3, n))
        c_aug[:, 0] = c
        out = np.empty((P, 3, n))
        for i in range(P):
            us.insert(0, moves[min(i, M - 1)])
            y = c_aug.copy()
            for a in range(s.na):
                y += A[a] @ ys[a]
            for b in range(s.nb):
                y += B[b] @ us[b]
            ys.insert(0, y)
            out[i] = y
        g = self.y_mean + self.y_std * out[:, :, 0]
        G = self.y_std[None, :, None] * out[:, :, 1:]
        return g, G

    def symbolic(self, y_past, u_past, torque_nm, z, P: int, M: int,
                 speed_rpm=DEFAULT_SPEED_RPM) -> list:
        """The same predictions as CasADi expressions (y_past: na x 3, u_past: nb-1 x 3, the
        load and speed symbols or numbers, z the 3M moves): a list of P 3-vectors, physical
        units. The MPC builds its QP data from them as one compiled function per cycle. A
        load-only model's expressions do not depend on the speed."""
        s = self.structure
        r = (torque_nm - self.y_mean[0]) / self.y_std[0]
        terms = s.powers(r, self.sigma(speed_rpm)) if s.speed_degree else \
            [r ** d for d in range(s.degree + 1)]
        theta = self.theta.reshape(s.n_base, s.n_sched, 3)
        coef = [sum(ca.DM(theta[b, d]) * terms[d] for d in range(s.n_sched))
                for b in range(s.n_base)]                  # n_base 3-vectors (per output)

        def block(first):          # 3 x 3 [out, in]: column i is the coefficient of input i
            return ca.horzcat(*coef[first:first + 3])
        A = [block(3 * a) for a in range(s.na)]
        B = [block(3 * s.na + 3 * b) for b in range(s.nb)]
        c = coef[-1]
        ym, ys = ca.DM(self.y_mean), ca.DM(self.y_std)
        um, us_ = ca.DM(self.u_mean), ca.DM(self.u_std)
        yn = [(ca.vec(y_past[a, :].T) - ym) / ys for a in range(s.na)]
        un = [(ca.vec(u_past[j, :].T) - um) / us_ for j in range(s.nb - 1)]
        out = []
        for i in range(P):
            j = min(i, M - 1)
            un.insert(0, (z[3 * j:3 * j + 3] - um) / us_)
            y = c
            for a in range(s.na):
                y = y + ca.mtimes(A[a], yn[a])
            for b in range(s.nb):
                y = y + ca.mtimes(B[b], un[b])
            yn.insert(0, y)
            out.append(ym + ys * y)
        return out

    def predict_one(self, y_past, u_now_and_past, torque_nm: float,
                    speed_rpm: float = DEFAULT_SPEED_RPM) -> np.ndarray:
        """y_k from y_{k-1}, ... (na, most recent first), u_k, u_{k-1}, ... (nb), the load
        of cycle k-1 and the speed of cycle k (one compiled CasADi call: the estimator's
        per-cycle prediction)."""
        s = self.structure
        fn = self.__dict__.get("_one_step")
        if fn is None:
            v = ca.SX.sym("v", 3 * s.na + 3 * s.nb + 2)      # one argument: one conversion
            yp = ca.reshape(v[:3 * s.na], 3, s.na).T
            up = ca.reshape(v[3 * s.na + 3:3 * s.na + 3 * s.nb], 3, s.nb - 1).T
            y = self.symbolic(yp, up, v[-2], v[3 * s.na:3 * s.na + 3], 1, 1, v[-1])[0]
            fn = self.__dict__["_one_step"] = ca.Function("lpv_one_step", [v], [y])
        v = np.concatenate([np.asarray(y_past, float)[:s.na].ravel(),
                            np.asarray(u_now_and_past, float)[:s.nb].ravel(),
                            [float(torque_nm), float(speed_rpm)]])
        return fn(v).full().ravel()

    # -- artifact ----------------------------------------------------------------------------
    def identity(self) -> str:
        return coefficients_sha256(self)[:12]

    def to_json(self) -> dict:
        body = dict(kind=KIND, version=VERSION, inputs=list(INPUTS), outputs=list(OUTPUTS),
                    scheduling=SCHEDULING, structure=self.structure.as_recorded(),
                    u_mean=self.u_mean.tolist(), u_std=self.u_std.tolist(),
                    y_mean=self.y_mean.tolist(), y_std=self.y_std.tolist(),
                    theta=self.theta.tolist(), training=self.training, metrics=self.metrics)
        if self.structure.speed_degree:
            body.update(scheduling=[SCHEDULING, "speed_rpm"], speed_mean=self.speed_mean,
                        speed_std=self.speed_std)
        body["coefficients_sha256"] = coefficients_sha256(self)
        return body

    def save(self, folder: str | Path) -> Path:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / "model.json"
        path.write_text(json.dumps(self.to_json(), indent=1) + "\n")
        return path


def coefficients_sha256(m: LpvArx) -> str:
    """The hash of what the model computes with (structure, normalisation, coefficients), as
    written to the file (JSON floats round-trip exactly)."""
    d = dict(structure=m.structure.as_recorded(), u_mean=m.u_mean.tolist(),
             u_std=m.u_std.tolist(), y_mean=m.y_mean.tolist(), y_std=m.y_std.tolist(),
             theta=m.theta.tolist())
    if m.structure.speed_degree:
        d.update(speed_mean=m.speed_mean, speed_std=m.speed_std)
    blob = json.dumps(d, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def load_model(folder: str | Path | None = None) -> LpvArx:
    """The model of `folder` (default: the committed one), verified: kind, version, shapes,
    finite values and the recorded hash of its coefficients."""
    folder = Path(folder or DEFAULT_MODEL)
    path = folder / "model.json" if folder.is_dir() or not folder.suffix else folder
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        raise LpvModelError(f"{path}: no LPV model (make one with `engine-mpc identify-lpv`)") \
            from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise LpvModelError(f"{path}: not an LPV model file ({exc})") from None
    if not isinstance(d, dict) or d.get("kind") != KIND:
        raise LpvModelError(f"{path}: not an LPV model file (kind {d.get('kind') if isinstance(d, dict) else None!r})")
    if d.get("version") != VERSION:
        raise LpvModelError(f"{path}: LPV model version {d.get('version')!r}, this build reads "
                            f"version {VERSION}: re-identify it with `engine-mpc identify-lpv`")
    try:
        s = Structure(**d["structure"])
        arr = {k: np.asarray(d[k], dtype=float) for k in ("u_mean", "u_std", "y_mean", "y_std",
                                                           "theta")}
    except (KeyError, TypeError, ValueError) as exc:
        raise LpvModelError(f"{path}: malformed LPV model ({type(exc).__name__}: {exc})") from None
    shapes = dict(u_mean=(3,), u_std=(3,), y_mean=(3,), y_std=(3,), theta=(s.n_params, 3))
    for k, shape in shapes.items():
        if arr[k].shape != shape:
            raise LpvModelError(f"{path}: {k} has shape {arr[k].shape}, expected {shape}")
        if not np.all(np.isfinite(arr[k])):
            raise LpvModelError(f"{path}: {k} holds non-finite values")
    if np.any(arr["u_std"] <= 0) or np.any(arr["y_std"] <= 0):
        raise LpvModelError(f"{path}: a normalisation scale is not positive")
    m = LpvArx(s, arr["u_mean"], arr["u_std"], arr["y_mean"], arr["y_std"], arr["theta"],
               d.get("training", {}), d.get("metrics", {}))
    if s.speed_degree:
        try:
            m.speed_mean, m.speed_std = float(d["speed_mean"]), float(d["speed_std"])
        except (KeyError, TypeError, ValueError) as exc:
            raise LpvModelError(f"{path}: a model scheduled on speed without its speed "
                                f"normalisation ({type(exc).__name__}: {exc})") from None
        if not (math.isfinite(m.speed_mean) and math.isfinite(m.speed_std) and m.speed_std > 0):
            raise LpvModelError(f"{path}: its speed normalisation is not finite and positive")
    if d.get("coefficients_sha256") != coefficients_sha256(m):
        raise LpvModelError(f"{path}: its coefficients do not match their recorded SHA-256 "
                            "(the file was changed or damaged)")
    return m


# -- identification ---------------------------------------------------------------------------
def regression_rows(structure: Structure, U: np.ndarray, Y: np.ndarray, segment: np.ndarray,
                    mask: np.ndarray) -> np.ndarray:
    """Row indices k (inside `mask`) whose lags lie in the same segment and inside the mask."""
    s = structure
    lag = max(s.na, s.nb - 1)
    ok = np.zeros(len(U), dtype=bool)
    for seg in np.unique(segment[mask]):
        rows = np.nonzero(mask & (segment == seg))[0]
        if len(rows) <= lag:
            continue
        # a segment's rows are contiguous in the data set
        ok[rows[lag:]] = True
    return np.nonzero(ok)[0]


def base_regressors(structure: Structure, Un: np.ndarray, Yn: np.ndarray, k: np.ndarray):
    s = structure
    cols = [Yn[k - i] for i in range(1, s.na + 1)] + [Un[k - j] for j in range(s.nb)]
    return np.concatenate(cols + [np.ones((len(k), 1))], axis=1)


def kept_columns(structure: Structure) -> np.ndarray:
    """The expanded regressors the fit uses. The load ρ is the previous torque, itself the
    first regressor: ρ^d times the constant is ρ^(d-1) times that regressor, the same column.
    The intercept therefore stays constant and the load's effect on the offset goes through
    the torque coefficient; with the duplicates the split between the two would be arbitrary,
    and it matters once the model is frozen over a horizon."""
    s = structure
    keep = np.ones((s.n_base, s.degree + 1, s.speed_degree + 1), dtype=bool)
    keep[-1, 1:, :] = False      # the intercept keeps its speed terms: the speed is no regressor
    return keep.ravel()


def check_data(U: np.ndarray, Y: np.ndarray, segment: np.ndarray, structure: Structure,
               train: np.ndarray) -> None:
    """Refuse data the fit would turn into a meaningless model, saying why."""
    if U.ndim != 2 or U.shape[1] != 3 or Y.shape != U.shape or len(segment) != len(U):
        raise LpvModelError(f"identification data must be N x 3 inputs and outputs with a "
                            f"segment per row, got {U.shape}, {Y.shape}, {segment.shape}")
    bad = ~(np.all(np.isfinite(U), axis=1) & np.all(np.isfinite(Y), axis=1))
    if bad.any():
        raise LpvModelError(f"identification data hold {int(bad.sum())} non-finite row(s) "
                            f"(first: row {int(np.argmax(bad))}); clean or regenerate the data set")
    rows = regression_rows(structure, U, Y, segment, train)
    need = 10 * structure.n_params
    if len(rows) < need:
        raise LpvModelError(f"identification data too short: {len(rows)} usable training rows for "
                            f"{structure.n_params} parameters per output (need at least {need})")
    for i, name in enumerate(INPUTS):
        if np.ptp(U[rows, i]) <= 1e-9 * max(1.0, abs(float(U[rows[0], i]))):
            raise LpvModelError(f"input {name} is constant in the identification data: its "
                                "effect cannot be identified (excite it, e.g. `engine-mpc datagen`)")
    for i, name in enumerate(OUTPUTS):
        if np.ptp(Y[rows, i]) <= 1e-9 * max(1.0, abs(float(Y[rows[0], i]))):
            raise LpvModelError(f"output {name} is constant in the identification data")


def identify(U: np.ndarray, Y: np.ndarray, segment: np.ndarray, train: np.ndarray,
             structure: Structure = Structure(), training: dict | None = None,
             speed_rpm: np.ndarray | None = None) -> LpvArx:
    """Least squares of the LPV-ARX coefficients on the training rows; `speed_rpm` (per row)
    for a structure scheduled on speed."""
    U, Y, segment = np.asarray(U, float), np.asarray(Y, float), np.asarray(segment)
    train = np.asarray(train, bool)
    check_data(U, Y, segment, structure, train)
    rows = regression_rows(structure, U, Y, segment, train)
    u_mean, u_std = U[train].mean(0), U[train].std(0)
    y_mean, y_std = Y[train].mean(0), Y[train].std(0)
    speed_mean, speed_std = DEFAULT_SPEED_RPM, 1.0
    if structure.speed_degree:
        if speed_rpm is None or len(speed_rpm) != len(U):
            raise LpvModelError("a model scheduled on speed needs the speed of every row")
        speed_rpm = np.asarray(speed_rpm, float)
        speed_mean, speed_std = float(speed_rpm[train].mean()), float(speed_rpm[train].std())
        if not speed_std > 1.0:
            raise LpvModelError(f"the speed is (nearly) constant in the identification data "
                                f"({speed_rpm[train].min():.0f}-{speed_rpm[train].max():.0f} "
                                "rpm): a speed schedule cannot be identified (speed_degree 0, or "
                                "`engine-mpc datagen --speed-range`)")
    Un, Yn = (U - u_mean) / u_std, (Y - y_mean) / y_std
    base = base_regressors(structure, Un, Yn, rows)
    sig = (speed_rpm[rows] - speed_mean) / speed_std if structure.speed_degree else \
        np.zeros(len(rows))
    sched = np.stack(structure.powers(Yn[rows - 1, 0], sig) if structure.speed_degree else
                     [Yn[rows - 1, 0] ** d for d in range(structure.degree + 1)], 1)
    Phi = np.einsum("nb,nd->nbd", base, sched).reshape(len(rows), -1)
    keep = kept_columns(structure)
    Phi_full_cols = Phi.shape[1]
    Phi = Phi[:, keep]
    lam = structure.ridge * float(np.mean(Phi ** 2))
    lhs = Phi.T @ Phi + lam * len(rows) * np.eye(Phi.shape[1])
    if not np.all(np.isfinite(lhs)) or np.linalg.cond(lhs) > 1e14:
        raise LpvModelError("identification data do not excite the model: the least-squares "
                            "problem is singular (inputs too correlated or too few distinct "
                            "operating points)")
    theta = np.zeros((Phi_full_cols, 3))
    theta[keep] = np.linalg.solve(lhs, Phi.T @ Yn[rows])
    fit = Phi @ theta[keep]
    resid = Yn[rows] - fit
    m = LpvArx(structure, u_mean, u_std, y_mean, y_std, theta, dict(training or {}),
               speed_mean=speed_mean, speed_std=speed_std)
    m.metrics["train_one_step_nrmse_pct"] = {
        k: float(100 * np.sqrt(np.mean(resid[:, i] ** 2)) * y_std[i] / np.ptp(Y[rows, i]))
        for i, k in enumerate(("torque", "p_man", "nox"))}
    m.training.update(rows=int(len(rows)), parameters_per_output=structure.n_params)
    return m


def multistep_predictions(m: LpvArx, U: np.ndarray, Y: np.ndarray, segment: np.ndarray,
                          mask: np.ndarray, steps: int = 5, speed_rpm: np.ndarray | None = None):
    """For every k inside `mask` with its history and `steps` future rows in the same segment:
    the predictions of y_{k+1..k+steps} from measurements up to k and the true inputs, the model
    frozen at the load of k (and the speed of k+1: the rows' `speed_rpm`, default
    DEFAULT_SPEED_RPM) as the MPC uses it. Returns (k, Yhat (n, steps, 3))."""
    s = m.structure
    ks = regression_rows(s, U, Y, segment, mask) - 1          # k: y_k and its lags known
    ks = ks[ks >= max(s.na - 1, s.nb - 1)]
    end = {seg: np.nonzero(mask & (segment == seg))[0][-1] for seg in np.unique(segment[mask])}
    ks = np.array([k for k in ks if k + steps <= end[segment[k]] and segment[k] == segment[k + 1]
                   ], dtype=int)
    Un, Yn = (U - m.u_mean) / m.u_std, (Y - m.y_mean) / m.y_std
    theta = m.theta.reshape(s.n_base, s.n_sched, 3)
    rho = Yn[ks, 0]
    if s.speed_degree:
        speed = np.full(len(U), DEFAULT_SPEED_RPM) if speed_rpm is None else \
            np.asarray(speed_rpm, float)
        sched = np.stack(s.powers(rho, m.sigma(speed[ks + 1])), 1)
    else:
        sched = np.stack([rho ** d for d in range(s.degree + 1)], 1)
    coef = np.einsum("bdo,nd->nbo", theta, sched)
    hist_y = [Yn[ks - i] for i in range(s.na)]                 # y_k, y_{k-1}, ...
    hist_u = [Un[ks - j] for j in range(s.nb - 1)]             # u_k, ...
    out = np.empty((len(ks), steps, 3))
    for i in range(steps):
        hist_u.insert(0, Un[ks + 1 + i])
        base = np.concatenate(hist_y[:s.na] + hist_u[:s.nb] + [np.ones((len(ks), 1))], axis=1)
        yn = np.einsum("nb,nbo->no", base, coef)
        hist_y.insert(0, yn)
        out[:, i] = m.y_mean + m.y_std * yn
    return ks, out
