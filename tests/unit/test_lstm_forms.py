"""The three forms of the LSTM engine model (torch, numpy, CasADi) are one network."""
import casadi as ca
import numpy as np
import pytest
import torch

from engine_lstm.artifact import Architecture, ArtifactError, load_artifact
from engine_lstm.casadi_model import lstm_function
from engine_lstm.numpy_model import NumpyLstm
from engine_lstm.torch_model import state_to_x, x_to_state

from helpers import random_artifact, random_inputs


def rel_err(a, b):
    return np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-3))


@pytest.mark.parametrize("arch", [Architecture(), Architecture(speed_input=True),
                                  Architecture(n_fc=8, n_lstm=5, relu_output=True)])
def test_numpy_and_casadi_agree_from_random_states(arch):
    art, _ = random_artifact(1, arch)
    np_model = NumpyLstm(art)
    f = lstm_function(art)
    f_mx = lstm_function(art, sym=ca.MX)
    rng = np.random.default_rng(2)
    for _ in range(5):
        x = rng.uniform(-1, 1, arch.n_x)
        xn, xc, xm = x.copy(), x.copy(), x.copy()
        for u in random_inputs(rng, 30, arch.n_u):
            xn, yn = np_model.step(xn, u)
            xc_, yc = f(xc, u)
            xm_, ym = f_mx(xm, u)
            xc, xm = np.array(xc_).ravel(), np.array(xm_).ravel()
            assert rel_err(np.array(yc).ravel(), yn) < 1e-9
            assert rel_err(np.array(ym).ravel(), yn) < 1e-9
            assert rel_err(xc, xn) < 1e-9 and rel_err(xm, xn) < 1e-9


def test_torch_and_numpy_agree_on_sequences_from_random_states():
    art, net = random_artifact(3)
    np_model = NumpyLstm(art)
    rng = np.random.default_rng(4)
    H = art.arch.n_lstm
    for _ in range(3):
        x0 = rng.uniform(-1, 1, art.arch.n_x)
        U = random_inputs(rng, 40)
        X_np, Y_np = np_model.simulate(x0, U)
        un = torch.as_tensor((U - art.u_mean) / art.u_std)[None]
        with torch.no_grad():
            yn, state = net(un, x_to_state(x0, H))
        Y_t = yn[0].numpy() * art.y_std + art.y_mean
        assert rel_err(Y_t, Y_np) < 1e-9
        assert rel_err(state_to_x(state), X_np[-1]) < 1e-9


def test_artifact_round_trip_and_refusals(tmp_path):
    art, _ = random_artifact(6)
    art.save(tmp_path / "m")
    back = load_artifact(tmp_path / "m")
    assert back.identity == art.identity and back.arch == art.arch
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, art.arch.n_x)
    u = random_inputs(rng, 1)[0]
    assert np.array_equal(NumpyLstm(back).step(x, u)[1], NumpyLstm(art).step(x, u)[1])
    with pytest.raises(ArtifactError, match="missing"):
        load_artifact(tmp_path / "nothing")
    (tmp_path / "m" / "model.json").write_text("{broken")
    with pytest.raises(ArtifactError, match="model.json"):
        load_artifact(tmp_path / "m")


def test_steady_state_is_a_fixed_point():
    # a contracting network, as a trained one is (at gain 1 this seed's is not: the iteration
    # wanders and whether the root solve lands depends on the machine's last-bit rounding)
    art, _ = random_artifact(7, gain=0.8)
    m = NumpyLstm(art)
    u = [46.0, 2.0, 85.0]
    x, y = m.steady_state(u)
    x2, y2 = m.step(x, u)
    assert np.max(np.abs(x2 - x)) < 1e-9 and np.allclose(y, y2)


@pytest.mark.parametrize("arch", [Architecture(), Architecture(speed_input=True),
                                  Architecture(n_fc=8, n_lstm=5, relu_output=True)])
def test_the_compiled_step_the_estimator_runs_equals_the_numpy_form(arch):
    """engine_lstm.clstm (csrc/lstm_model.h, portable math): what the state estimator steps."""
    from engine_lstm.clstm import CompiledLstm, available, model_form
    if available() is not None:
        pytest.skip(f"no compiled LSTM step here: {available()}")
    art, _ = random_artifact(3, arch)
    np_model, c_model = NumpyLstm(art), CompiledLstm(art)
    assert model_form(art).backend == "compiled" and model_form(art, "numpy").backend == "numpy"
    rng = np.random.default_rng(4)
    for _ in range(5):
        x = rng.uniform(-1, 1, arch.n_x)
        xn, xc = x.copy(), x.copy()
        for u in random_inputs(rng, 30, arch.n_u):
            xn, yn = np_model.step(xn, u)
            xc, yc = c_model.step(xc, u)
            assert rel_err(yc, yn) < 1e-12 and rel_err(xc, xn) < 1e-12
    with pytest.raises(ValueError, match="state of shape"):
        c_model.step(np.zeros(3), random_inputs(rng, 1, arch.n_u)[0])


def test_the_compiled_steady_state_is_the_numpy_forms_fixed_point():
    from engine_lstm.clstm import CompiledLstm, available
    if available() is not None:
        pytest.skip(f"no compiled LSTM step here: {available()}")
    art, _ = random_artifact(7, gain=0.8)
    u = [46.0, 2.0, 85.0]
    xa, ya = NumpyLstm(art).steady_state(u)
    xb, yb = CompiledLstm(art).steady_state(u)
    assert np.max(np.abs(xa - xb)) < 1e-9 and rel_err(yb, ya) < 1e-9
    x2, _ = CompiledLstm(art).step(xb, u)
    assert np.max(np.abs(x2 - xb)) < 1e-9
