"""acados on our problem (solver acados_*): built once and cached, it answers the same problem
as IPOPT on a tiny LSTM; where it cannot be set up the NMPC refuses it with the reason and runs
the default solver."""
import numpy as np
import pytest

from engine_lstm.artifact import Architecture
from engine_lstm.numpy_model import NumpyLstm
from helpers import random_artifact
from nmpc_node import acados_solver
from nmpc_node.config import ConfigError, NmpcConfig
from nmpc_node.core import NmpcCore

U0 = np.array([46.0, 2.0, 85.0])


def acados_core(art, variant, progress=None):
    """The NMPC core on acados' `variant` (MX code)."""
    return NmpcCore(art, NmpcConfig(), solver=acados_solver.AcadosSolver(
        art, NmpcConfig(), variant, progress=progress))


@pytest.fixture(scope="module")
def tiny():
    # 4 units per layer: acados generates and compiles its solver in seconds
    return random_artifact(11, Architecture(n_fc=4, n_lstm=4), gain=1.0)[0]


@pytest.mark.parametrize("variant", ["sqp", "rti", "param"])
def test_acados_answers_the_problem_ipopt_answers(tiny, variant):
    why = acados_solver.setup_env()
    assert why is None, f"acados should be set up by scripts/setup.sh: {why}"
    said = []
    ac = acados_core(tiny, variant, said.append)
    ipopt = NmpcCore(tiny, NmpcConfig(solver="ipopt"))
    x0 = NumpyLstm(tiny).steady_state(U0)[0]
    cfg = NmpcConfig()
    u_prev = U0
    for t_ref in (230.0, 250.0, 250.0, 250.0):
        r = ac.solve(x0, u_prev, [t_ref] * 5, (2.0, 0.0, 10.0), 1500.0)
        ref = ipopt.solve(x0, u_prev, [t_ref] * 5, (2.0, 0.0, 10.0), 1500.0)
        assert r.ok, r.reason
        assert np.all(r.u >= np.array(cfg.u_lo) - 1e-9) and np.all(r.u <= np.array(cfg.u_hi) + 1e-9)
        if variant != "rti":      # one step per cycle: converged only after a few cycles
            assert r.cost <= ref.cost * 1.01 + 1e-9
        assert r.iterations >= 1 and r.solve_time_ms > 0 and len(r.predicted_nox_ppm) == 5
    # a second solver of the same (model, settings, formulation) loads the cached build
    again = []
    ac2 = acados_core(tiny, variant, again.append)
    assert again == [] and ac2.solver.build_s == pytest.approx(ac.solver.build_s) and ac.solver.build_s > 0
    assert len(said) <= 1


def test_acados_holds_one_move():
    with pytest.raises(ConfigError, match="control_horizon must be 1"):
        NmpcConfig(solver="acados_sqp", control_horizon=2)


def test_without_acados_the_solver_is_refused_and_the_default_runs(tiny, tmp_path, monkeypatch):
    monkeypatch.setenv("ENGINE_MPC_ACADOS", str(tmp_path / "nowhere"))
    monkeypatch.setattr(acados_solver, "_env_state", {})
    core = NmpcCore(tiny, NmpcConfig(solver="acados_sqp"))
    assert core.solver_used == NmpcConfig().solver
    assert "solver acados_sqp refused: acados is not set up" in core.solver_note
    assert f"using {NmpcConfig().solver}" in core.solver_note
    x0 = NumpyLstm(tiny).steady_state(U0)[0]
    assert core.solve(x0, U0, [250.0] * 5).ok


def test_bench_nmpc_lists_every_row_with_its_columns(capsys):
    """`engine-mpc bench nmpc --json`: the default drives the loop, the acados rows beside it
    (acados_param only here: the multiple-shooting builds take minutes for the paper's model)."""
    import json

    from nmpc_node import bench
    assert bench.main(["--json", "--profile", "paper_1500", "--cycles", "12", "--warmup", "2",
                       "--solvers", "sqp,acados_param,ipopt"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["default"] == NmpcConfig().solver == "sqp_compiled"
    assert list(out["solvers"]) == ["sqp_compiled", "sqp", "acados_param", "ipopt"]
    for name, row in out["solvers"].items():
        for col in ("mean_ms", "p99_ms", "max_ms", "max_cpu_ms", "cost_gap_p95_pct",
                    "failed_cycles", "build_s"):
            assert col in row, (name, col)
        assert row["failed_cycles"] == 0 and row["max_cpu_ms"] > 0
    assert out["solvers"]["acados_param"]["build_s"] > 0
    assert out["solvers"]["acados_param"]["interface_mean_ms"] > 0
    assert bench.main(["--solvers", "sqp,magic"]) == 2


def test_a_damaged_cached_solver_is_rebuilt(tiny, tmp_path, monkeypatch):
    """A truncated library in the cache (a killed build, a full disk) is rebuilt, not fatal."""
    monkeypatch.setattr(acados_solver, "CACHE", tmp_path)
    ac = acados_core(tiny, "param")
    lib = next(tmp_path.rglob("libacados_ocp_solver_*.so"))
    del ac
    lib.write_bytes(b"not an ELF file")
    said = []
    again = acados_core(tiny, "param", said.append)
    assert any("does not load" in m for m in said) and any("building" in m for m in said)
    x0 = NumpyLstm(tiny).steady_state(U0)[0]
    assert again.solve(x0, U0, [250.0] * 5).ok


def test_a_speed_aware_model_runs_in_acados():
    """A 4-input model (speed as an input): the speed is a stage parameter of the acados OCP."""
    art = random_artifact(5, Architecture(n_fc=4, n_lstm=4, speed_input=True), gain=1.0)[0]
    ac = acados_core(art, "param")
    ipopt = NmpcCore(art, NmpcConfig(solver="ipopt"))
    x0 = NumpyLstm(art).steady_state(np.r_[U0, 1700.0])[0]
    r = ac.solve(x0, U0, [250.0] * 5, (0.0, 0.0, 0.0), 1700.0)
    ref = ipopt.solve(x0, U0, [250.0] * 5, (0.0, 0.0, 0.0), 1700.0)
    assert r.ok and ref.ok and r.cost <= ref.cost * 1.01 + 1e-9
    # the speed reaches the model: another speed, another answer
    other = acados_core(art, "param").solve(
        x0, U0, [250.0] * 5, (0.0, 0.0, 0.0), 1200.0)
    assert not np.allclose(other.u, r.u)
