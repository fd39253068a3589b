"""`engine-mpc eval-model` across speed: a co-simulation whose dyno speed follows datagen's
schedule, and NRMSE per 250-rpm bin, each normalised by the whole run's range."""
import json

import numpy as np
import pytest

from engine_lstm import evaluate
from engine_lstm.artifact import SPEED_ARTIFACT, Architecture
from helpers import random_artifact


def test_a_bins_error_is_normalised_by_the_whole_runs_range():
    speed = np.array([1000.0, 1100.0, 1300.0, 1400.0, 1600.0])
    y = np.column_stack([np.arange(5.0) * 10] * 3)        # whole range 40 in every column
    pred = y.copy()
    pred[2:4] += 4.0                                       # only the 1250-1500 bin is off
    bins = evaluate.speed_bins(speed, y, pred)
    assert [b["speed_rpm"] for b in bins] == [[1000.0, 1250.0], [1250.0, 1500.0],
                                              [1500.0, 1750.0]]
    assert [b["cycles"] for b in bins] == [2, 2, 1]
    assert bins[0]["nrmse"]["nox"] == 0.0 and bins[2]["nrmse"]["torque"] == 0.0
    assert bins[1]["nrmse"]["p_man"] == pytest.approx(100.0 * 4.0 / 40.0)


def test_eval_model_lists_the_speed_bins_of_a_varying_speed_cosimulation(tmp_path, capsys):
    art = random_artifact(2, Architecture(n_fc=5, n_lstm=4, speed_input=True), gain=1.0)[0]
    art.save(tmp_path / "m")
    rc = evaluate.main(["--artifact", str(tmp_path / "m"), "--no-validation", "--cycles", "240",
                        "--speed-range", "1000", "2000", "--json", "--plot",
                        str(tmp_path / "c.png")])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["cosim_speed_range_rpm"] == [1000.0, 2000.0] and (tmp_path / "c.png").exists()
    bins = out["cosim_speed_bins"]
    assert sum(b["cycles"] for b in bins) == 240
    assert all(b["speed_rpm"][1] - b["speed_rpm"][0] == 250.0 for b in bins)
    assert all(set(b["nrmse"]) == {"nox", "p_man", "torque"} for b in bins)
    # the same inputs at one speed: the actuator sequence is the seed's either way
    U, _, _ = evaluate.cosimulate(art, 101, 50, speed_range=(1000.0, 2000.0))
    U1, _, _ = evaluate.cosimulate(art, 101, 50, 1500.0)
    assert np.array_equal(U[:, :3], U1[:, :3]) and np.all(U1[:, 3] == 1500.0)
    assert evaluate.main(["--artifact", str(tmp_path / "m"), "--no-validation", "--cycles", "5",
                          "--speed-range", "500", "2000"]) == 2


@pytest.mark.skipif(not (SPEED_ARTIFACT / "model.json").exists(),
                    reason="no committed speed-aware model")
def test_the_committed_speed_aware_model_holds_across_the_range(tmp_path, capsys):
    """The issue's bar (NRMSE <= 1 % overall and per bin) on a shorter fresh co-simulation."""
    rc = evaluate.main(["--artifact", "speed_aware", "--no-validation", "--cycles", "1500",
                        "--seed", "404", "--json", "--plot", str(tmp_path / "c.png")])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["cosim_speed_range_rpm"] == [1000.0, 2000.0]     # the range it was trained on
    assert max(out["cosim"].values()) <= 1.0, out["cosim"]
    for b in out["cosim_speed_bins"]:
        assert max(b["nrmse"].values()) <= 1.0, b
