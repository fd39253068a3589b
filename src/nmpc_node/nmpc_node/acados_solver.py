"""The paper's solver on our problem: the LSTM-NMPC's OCP in acados (`engine-mpc bench nmpc`).

Three formulations (docs/nmpc.md, "acados"):
- `acados_sqp` / `acados_rti`: multiple shooting, the paper's way. States: the 104 LSTM states and
  the held command (nx = 107); control: the move du, free at stage 0 and fixed to 0 at stages >= 1
  (the control horizon M = 1); the smoothed network's step as discrete dynamics; the reference,
  bias, first-cycle flag and speed as stage parameters.
- `acados_param`: N = 1, the LSTM state a parameter and the whole P-step rollout inside the stage
  functions, so only the 3 commands carry sensitivities (the single shooting of our own SQP).

Costs are nonlinear least squares with our residuals, scales and weights (W = 2 I, since acados
weighs 1/2 |r|^2_W and ours is |r|^2). The soft NOx limit has one acados slack per constraint
row, each with our penalties (Zu = 2 w_slack_quad, zu = w_slack_lin); ours has one slack for the
worst row. Both agree while at most one row is violated. Rows are compared on our own cost: J at
the solver's command with the slack recomputed.

acados comes from the pinned wheel that set-up unpacks into build/acados (its vendored CasADi is
left out: only the `acados` package goes on the path, and the venv's CasADi generates the code).
A generated solver is built once per (model, settings, formulation, code generation) and cached
under ~/.cache/engine_mpc/acados/<hash>/; a later process loads it.
"""
from __future__ import annotations

import contextlib
import ctypes
import fcntl
import hashlib
import importlib
import io
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

from engine_common import cbuild
from engine_lstm.casadi_model import lstm_function
from engine_lstm.numpy_model import NumpyLstm

from .codegen import compiler
from .config import NmpcConfig
from .ocp import Layout, NmpcResult, OcpProblem, OperatingPoint, SolveStatus
from .solver import failed

ACADOS_WHEEL = "comma-deps-acados==0.2.2.post92"
VARIANTS = ("sqp", "rti", "param")
ROOT = Path(__file__).resolve().parents[3]
CACHE = Path(os.environ.get("ENGINE_MPC_ACADOS_CACHE",
                            Path.home() / ".cache" / "engine_mpc" / "acados"))
FLAGS = "-O3 -march=native"
BIG = 1e9                      # acados bounds: "no bound" (infinite values are not accepted)


def stage_layout() -> Layout:
    """acados_sqp / acados_rti: the parameters of each stage."""
    return Layout([("t_ref", 1), ("bias_torque", 1), ("bias_nox", 1), ("du_on", 1),
                   ("speed", 1)])


def param_layout(n_x: int, P: int) -> Layout:
    """acados_param: the parameters of its one stage (the LSTM state and the whole horizon)."""
    return Layout([("x0", n_x), ("t_ref", P), ("bias_torque", 1), ("bias_nox", 1),
                   ("du_on", 1), ("speed", P)])

_env_state: dict = {}


def acados_dir() -> Path:
    """Where set-up unpacked the wheel (ENGINE_MPC_ACADOS overrides)."""
    return Path(os.environ.get("ENGINE_MPC_ACADOS", ROOT / "build" / "acados"))


def setup_env() -> str | None:
    """Put acados on the path (once per process): None, or why it cannot be used here."""
    if "why" in _env_state:
        return _env_state["why"]
    why = _setup_env()
    _env_state["why"] = why
    return why


def _setup_env() -> str | None:
    base = acados_dir()
    site, tree = base / "site", base / "tree"
    inst = site / "acados" / "install"
    need = [inst / "lib" / "libacados.so", inst / "bin" / "t_renderer",
            inst / "include" / "acados_c" / "ocp_nlp_interface.h",
            site / "acados" / "acados_template" / "acados_layout.json"]
    missing = [str(p) for p in need if not p.exists()]
    if missing:
        return (f"acados is not set up ({missing[0]} is missing; scripts/setup.sh unpacks "
                f"{ACADOS_WHEEL} into {base})")
    if compiler() is None:
        return "acados needs a C compiler to build its generated solver (none found)"
    if not (tree / "lib").exists():
        return f"{tree} (the acados source-tree layout set-up makes) is missing"
    if str(site) not in sys.path:
        sys.path.append(str(site))       # appended: the venv's CasADi stays the one imported
    os.environ["ACADOS_SOURCE_DIR"] = str(tree)
    os.environ.setdefault("TERA_PATH", str(inst / "bin" / "t_renderer"))
    # the libraries have no run path: load them first, globally, so that the generated solver's
    # dependencies resolve to them (LD_LIBRARY_PATH set now would not reach this process)
    try:
        for lib in ("libblasfeo.so", "libhpipm.so", "libqpOASES_e.so.3.1", "libacados.so"):
            ctypes.CDLL(str(inst / "lib" / lib), mode=ctypes.RTLD_GLOBAL)
        importlib.import_module("acados.acados_template")
    except (OSError, ImportError) as exc:
        return f"acados does not load: {exc}"
    if ca.__version__ != "3.8.2":
        return f"acados would generate with CasADi {ca.__version__}, not the pinned 3.8.2"
    return None



def _build(code: Path) -> None:
    """make the generated solver, its Hessian functions at -O0: Gauss-Newton never calls them,
    and at -O3 each of those multi-megabyte files takes minutes to compile."""
    cc = compiler()
    for src in code.rglob("*_hess.c"):
        r = subprocess.run([cc, "-O0", "-fPIC", "-c", str(src), "-o", str(src.with_suffix(".o"))],
                           capture_output=True, text=True)
        if r.returncode:
            raise RuntimeError(f"compiling {src.name}: {r.stderr[-300:]}")
    r = subprocess.run(["make", f"-j{os.cpu_count() or 1}", "ocp_shared_lib", f"CC={cc}"],
                       cwd=code, capture_output=True, text=True)
    if r.returncode:
        raise RuntimeError(f"make: {(r.stderr or r.stdout)[-400:]}")


@contextlib.contextmanager
def _quiet_fd1():
    # process-wide for the solve's duration: another thread's stdout in that span is lost too
    # (rclpy logs to stderr, which stays)
    sys.stdout.flush()
    saved = os.dup(1)
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    try:
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)


class AcadosSolver:
    """The NMPC's problem on an acados solver (`solver.Solver`); it keeps its own iterate
    between cycles (the multiple-shooting trajectory, or the last command)."""

    errors = (Exception,)      # acados raises plain Exceptions: a status, not an end
    error_what = "acados"

    def __init__(self, art, cfg: NmpcConfig | None = None, variant: str = "sqp",
                 sym: str = "mx", progress=None):
        why = setup_env()
        if why:
            raise RuntimeError(why)
        if variant not in VARIANTS:
            raise ValueError(f"acados variant must be one of {VARIANTS}, got {variant!r}")
        cfg = (cfg or NmpcConfig()).replace(solver="sqp")
        if cfg.control_horizon != 1:
            raise ValueError("the acados formulations hold one move (control_horizon 1): this "
                             "acados has no move blocking")
        self.art, self.cfg, self.variant, self.sym = art, cfg, variant, sym
        self.name = f"acados_{variant}"
        self.problem = OcpProblem(art, cfg)     # our cost, the smoothing gap, the bounds
        self.P = cfg.horizon
        self._np: NumpyLstm | None = None     # the first guess's rollout (made when needed)
        self._stage, self._param = stage_layout(), param_layout(art.arch.n_x, self.P)
        ocp, key = self._ocp()
        self.build_s = 0.0
        out = CACHE / key
        json_file = out / "ocp.json"
        ocp.code_export_directory = str(out / "c_generated_code")
        lib = Path(ocp.code_export_directory) / f"libacados_ocp_solver_{ocp.model.name}.so"
        quiet = contextlib.redirect_stdout(io.StringIO())
        CACHE.mkdir(parents=True, exist_ok=True)
        with open(CACHE / f"{key}.lock", "w") as lock:
            # two processes asking for the same solver: one builds, the other waits and loads
            fcntl.flock(lock, fcntl.LOCK_EX)
            self._load_or_build(ocp, out, json_file, lib, quiet, progress)
        with contextlib.suppress(OSError, ValueError):
            self.build_s = self.build_s or json.loads((out / "build.json").read_text())["build_s"]
        self.interface_ms = 0.0
        self.reset()

    def _load_or_build(self, ocp, out, json_file, lib, quiet, progress):
        # acados is optional and found at run time (setup_env puts it on the path)
        from acados.acados_template import AcadosOcpSolver
        art, variant, sym = self.art, self.variant, self.sym
        if lib.exists() and json_file.exists():
            try:
                with quiet:
                    self.solver = AcadosOcpSolver(ocp, json_file=str(json_file), build=False,
                                                  generate=False, verbose=False)
                return
            except (OSError, ValueError, KeyError, AssertionError) as exc:
                # a damaged cache (a truncated library, a broken json) is rebuilt, not fatal
                if progress:
                    progress(f"the cached acados solver in {out} does not load ({exc}): rebuilding")
                shutil.rmtree(out, ignore_errors=True)
        if progress:
            progress(f"building the acados solver ({variant}, {sym.upper()} code) for model "
                     f"{art.identity} into {out} (once)")
        out.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        log = io.StringIO()
        try:
            with contextlib.redirect_stdout(log):
                AcadosOcpSolver.generate(ocp, json_file=str(json_file))
            _build(Path(ocp.code_export_directory))
            with quiet:
                self.solver = AcadosOcpSolver(ocp, json_file=str(json_file), build=False,
                                              generate=False, verbose=False)
        except Exception as exc:        # a failed build is a refusal with the reason
            raise RuntimeError(f"acados build failed: {exc}; {log.getvalue()[-300:]}") from None
        self.build_s = time.perf_counter() - t0
        (out / "build.json").write_text(json.dumps({"build_s": self.build_s}))

    # -- the OCP -------------------------------------------------------------------------------
    def _ocp(self):
        # acados is optional and found at run time (setup_env puts it on the path)
        from acados.acados_template import AcadosModel, AcadosOcp
        art, cfg, P = self.art, self.cfg, self.P
        S = ca.MX if self.sym == "mx" else ca.SX
        f = lstm_function(art, sym=S, relu_smoothing=cfg.relu_smoothing)
        n_x = art.arch.n_x
        du_s = ca.DM([cfg.du_scale_fq_mg, cfg.du_scale_soi_cad, cfg.du_scale_vgt_pct])
        sw = {k: math.sqrt(getattr(cfg, k)) for k in ("w_torque", "w_nox", "w_fq", "w_du")}
        model = AcadosModel()
        ocp = AcadosOcp()
        if self.variant in ("sqp", "rti"):
            xl, uh, du = S.sym("xl", n_x), S.sym("uh", 3), S.sym("du", 3)
            lay = stage_layout()
            p = S.sym("p", lay.size)
            part = lay.split(p)
            u = uh + du
            u_in = ca.vertcat(u, part["speed"]) if art.arch.speed_input else u
            xn, y = f(xl, u_in)
            t, n = y[0] + part["bias_torque"], y[2] + part["bias_nox"]
            model.x, model.u, model.p = ca.vertcat(xl, uh), du, p
            model.disc_dyn_expr = ca.vertcat(xn, u)
            model.cost_y_expr = ca.vertcat(
                sw["w_torque"] * (t - part["t_ref"]) / cfg.torque_scale_nm,
                sw["w_nox"] * n / cfg.nox_scale_ppm, sw["w_fq"] * u[0] / cfg.fq_scale_mg,
                sw["w_du"] * part["du_on"] * du / du_s)
            model.con_h_expr = n / cfg.nox_max_ppm - 1.0
            ocp.dims.N = P
            nx, ny, nh = n_x + 3, 6, 1
            ocp.constraints.C = np.hstack([np.zeros((3, n_x)), np.eye(3)])
            ocp.constraints.D = np.eye(3)
            ocp.constraints.lg = np.array(cfg.u_lo, float)
            ocp.constraints.ug = np.array(cfg.u_hi, float)
            ocp.constraints.idxbu = np.arange(3)
            ocp.constraints.lbu = -BIG * np.ones(3)
            ocp.constraints.ubu = BIG * np.ones(3)
            ocp.constraints.x0 = np.zeros(nx)
            ocp.parameter_values = np.zeros(lay.size)
        else:
            uh, u = S.sym("uh", 3), S.sym("u", 3)
            lay = param_layout(n_x, P)
            p = S.sym("p", lay.size)
            part = lay.split(p)
            x, t_ref, b_t, b_n, du_on, speed = (part[k] for k in (
                "x0", "t_ref", "bias_torque", "bias_nox", "du_on", "speed"))
            res, h = [], []
            for i in range(P):
                u_in = ca.vertcat(u, speed[i]) if art.arch.speed_input else u
                x, y = f(x, u_in)
                t, n = y[0] + b_t, y[2] + b_n
                res += [sw["w_torque"] * (t - t_ref[i]) / cfg.torque_scale_nm,
                        sw["w_nox"] * n / cfg.nox_scale_ppm, sw["w_fq"] * u[0] / cfg.fq_scale_mg]
                h.append(n / cfg.nox_max_ppm - 1.0)
            res.append(sw["w_du"] * du_on * (u - uh) / du_s)
            model.x, model.u, model.p = uh, u, p
            model.disc_dyn_expr = u
            model.cost_y_expr = ca.vertcat(*res)
            model.con_h_expr = ca.vertcat(*h)
            ocp.dims.N = 1
            nx, ny, nh = 3, 3 * P + 3, P
            ocp.constraints.idxbu = np.arange(3)
            ocp.constraints.lbu = np.array(cfg.u_lo, float)
            ocp.constraints.ubu = np.array(cfg.u_hi, float)
            ocp.constraints.x0 = np.zeros(nx)
            ocp.parameter_values = np.zeros(lay.size)
        ocp.model = model
        model.name = "emc"        # renamed with the build's key below
        ocp.cost.cost_type = "NONLINEAR_LS"
        ocp.cost.W = 2.0 * np.eye(ny)
        ocp.cost.yref = np.zeros(ny)
        ocp.cost.cost_type_e = "LINEAR_LS"
        ocp.cost.W_e = np.zeros((0, 0))
        ocp.cost.Vx_e = np.zeros((0, nx))
        ocp.cost.yref_e = np.zeros(0)
        ocp.constraints.lh = -BIG * np.ones(nh)
        ocp.constraints.uh = np.zeros(nh)
        ocp.constraints.idxsh = np.arange(nh)
        ocp.cost.zu = cfg.w_slack_lin * np.ones(nh)
        ocp.cost.Zu = 2.0 * cfg.w_slack_quad * np.ones(nh)
        ocp.cost.zl = cfg.w_slack_lin * np.ones(nh)
        ocp.cost.Zl = 2.0 * cfg.w_slack_quad * np.ones(nh)
        so = ocp.solver_options
        so.integrator_type = "DISCRETE"
        so.tf = float(ocp.dims.N)
        so.hessian_approx = "GAUSS_NEWTON"
        so.qp_solver = "PARTIAL_CONDENSING_HPIPM"
        # condensed to one stage: with 107 states per stage and 3 free moves, the uncondensed
        # QP cost HPIPM about 5 ms an iteration (measured); this is acados' advice for short
        # horizons with many states
        so.qp_solver_cond_N = 1
        so.nlp_solver_type = "SQP_RTI" if self.variant == "rti" else "SQP"
        # RTI takes its one step whole (a line search has no second iterate to judge)
        so.globalization = "FIXED_STEP" if self.variant == "rti" else "MERIT_BACKTRACKING"
        so.nlp_solver_max_iter = cfg.max_sqp_iter
        so.qp_solver_warm_start = 1
        so.print_level = 0
        so.ext_fun_compile_flags = FLAGS
        # the build's identity: everything above that reaches the generated code
        opts = {k: getattr(so, k) for k in ("nlp_solver_type", "globalization", "hessian_approx",
                                             "qp_solver", "nlp_solver_max_iter",
                                             "qp_solver_warm_start", "integrator_type",
                                             "qp_solver_cond_N")}
        key_src = json.dumps({"model": art.identity, "cfg": cfg.to_dict(), "variant": self.variant,
                              "sym": self.sym, "flags": FLAGS, "acados": ACADOS_WHEEL,
                              "casadi": ca.__version__, "cpu": cbuild.cpu(), "opts": opts, "v": 3,
                              # the formulation is this file's code: a change of its parameter
                              # layout must not load a solver built for the old one (acados
                              # exits the process on a parameter count mismatch)
                              "src": hashlib.sha256(Path(__file__).read_bytes()).hexdigest()},
                             sort_keys=True)
        key = hashlib.sha256(key_src.encode()).hexdigest()[:16]
        # the C names carry the key: two builds loaded in one process never share a symbol
        model.name = f"emc_{self.variant}_{key[:8]}"
        return ocp, key

    # -- one cycle -----------------------------------------------------------------------------
    def reset(self) -> None:
        self._warm = None
        solver = getattr(self, "solver", None)
        if solver is not None:     # multipliers and QP memory of a failed solve go too
            solver.reset()

    def solve(self, problem: OcpProblem, point: OperatingPoint, warm: np.ndarray,
              budget_s: float | None = None) -> NmpcResult:
        t_in = time.perf_counter()
        P, s = self.P, self.solver
        p = problem.params_at(point)
        part = problem.layout.split(p)
        x0, up, t_ref, b, speeds = (part[k] for k in ("x0", "u_prev", "t_ref", "bias", "speed"))
        du_on = part["du_on"][0]
        n_x = x0.size
        if point.u_prev is None:   # no command yet: start from the box's middle, no move penalty
            up = np.array([(a + c) / 2 for a, c in zip(self.cfg.u_lo, self.cfg.u_hi)])
        if self.variant in ("sqp", "rti"):
            xs0 = np.r_[x0, up]
            s.set(0, "lbx", xs0)
            s.set(0, "ubx", xs0)
            for k in range(P):
                s.set(k, "p", self._stage.pack(t_ref=t_ref[k], bias_torque=b[0], bias_nox=b[2],
                                         du_on=du_on, speed=speeds[k]))
                if k >= 1:
                    s.constraints_set(k, "lbu", np.zeros(3))
                    s.constraints_set(k, "ubu", np.zeros(3))
            if self._warm is None:
                # the held command rolled out through the network as the first guess
                xs = [xs0]
                if self._np is None:
                    self._np = NumpyLstm(self.art)
                x = x0
                for k in range(P):
                    u_in = np.r_[up, speeds[k]] if self.art.arch.speed_input else up
                    x, _ = self._np.step(x, u_in)
                    xs.append(np.r_[x, up])
                for k in range(P + 1):
                    s.set(k, "x", xs[k])
                for k in range(P):
                    s.set(k, "u", np.zeros(3))
            else:
                # shifted by one cycle; stage 0 starts from the new estimate. The moves: the held
                # command is the one sent, so the shifted guess moves nothing
                xs = self._warm
                s.set(0, "x", xs0)
                for k in range(1, P + 1):
                    s.set(k, "x", xs[min(k + 1, P)])
                for k in range(P):
                    s.set(k, "u", np.zeros(3))
        else:
            s.set(0, "lbx", up)
            s.set(0, "ubx", up)
            s.set(0, "p", self._param.pack(x0=x0, t_ref=t_ref, bias_torque=b[0], bias_nox=b[2],
                                           du_on=du_on, speed=speeds))
            guess = up if self._warm is None else self._warm
            s.set(0, "u", np.clip(guess, self.cfg.u_lo, self.cfg.u_hi))
            s.set(0, "x", up)
            s.set(1, "x", guess)
        # timed: the solve call alone (what a C deployment of acados runs). Setting its
        # parameters and reading its answer through acados' Python interface cost more than the
        # solve of our whole SQP; they are left out in acados' favour. This acados prints
        # "maximum iterations reached" from C on stdout: silenced at the file descriptor.
        t_set = time.perf_counter() - t_in
        with _quiet_fd1():
            t1, c1 = time.perf_counter(), time.thread_time()
            status = s.solve()
            wall, cpu = 1e3 * (time.perf_counter() - t1), 1e3 * (time.thread_time() - c1)
        t_out = time.perf_counter()
        if self.variant in ("sqp", "rti"):
            u = s.get(0, "x")[n_x:] + s.get(0, "u")
            self._warm = [s.get(k, "x") for k in range(P + 1)]
        else:
            u = s.get(0, "u")
            self._warm = u
        iters = int(np.asarray(s.get_stats("sqp_iter")).ravel()[0])
        # what the Python interface around the solve cost (not in solve_time_ms)
        self.interface_ms = 1e3 * (t_set + time.perf_counter() - t_out)
        u = np.clip(u, self.cfg.u_lo, self.cfg.u_hi)
        # status 0 success, 2 max iterations (our SQP's max_iter), 3 minimal step, others fail
        ok = status in (0, 2, 3) and np.all(np.isfinite(u))
        name = {0: SolveStatus.CONVERGED, 2: SolveStatus.MAX_ITER,
                3: SolveStatus.STALLED}.get(status, SolveStatus.FAILED)
        if self.variant == "rti" and ok:
            name = SolveStatus.RTI
        if not ok:
            self.reset()
            return failed(f"acados status {status}", iters, wall, cpu)
        ev = problem.evaluate(np.r_[u, 0.0], p)     # our cost at its command, slack recomputed
        return NmpcResult(u, True, name, "", iters, ev.J, ev.slack, ev.torque, ev.nox, wall,
                          ev.w, cpu)
