"""The committed benchmark-ECU maps: what the calibration command produces, on the current ESM,
and a fair calibration (torque met, NOx within the limit) where the maps are used."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from benchmark_ecu_node.calibrate import (COARSE, FULL, Raw, Settings, envelope_points, esm_identity,
                                          evaluate, finish)
from benchmark_ecu_node.maps import default_maps_path, load_maps

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def maps():
    return load_maps()


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    """`engine-mpc calibrate-ecu --coarse` run from scratch, as a user would."""
    out = tmp_path_factory.mktemp("coarse") / "coarse.yaml"
    res = subprocess.run([str(BIN / "engine-mpc"), "calibrate-ecu", "--coarse", "--out", str(out)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "calibration " in res.stdout
    return load_maps(out)


def test_maps_were_calibrated_on_the_current_esm_parameters(maps):
    assert maps.doc["esm_params_sha256"] == esm_identity(), \
        "ESM parameters changed since the maps were calibrated: run engine-mpc calibrate-ecu"
    assert Settings.from_doc(maps.doc["settings"]) == FULL


def test_steady_state_at_the_grid_nodes_meets_torque_and_nox(maps):
    nodes, _ = envelope_points(maps, "nox")
    assert len(nodes) >= 0.6 * len(maps.fq.x) * len(maps.fq.y)
    r = evaluate(maps, nodes)
    assert r["converged"].all()
    assert r["torque_err_pct"].max() <= 1.0
    assert r["nox_ppm"].max() <= 500.0
    assert r["air_lambda"].min() >= 1.4
    v = maps.doc["verification"]["grid_nodes"]   # the file reports what the ESM gives
    assert v["points"] == len(nodes)
    assert v["nox_ppm_max"] == pytest.approx(r["nox_ppm"].max(), abs=0.05)


def test_steady_state_at_the_cell_centres_meets_torque_and_nox(maps):
    _, centres = envelope_points(maps, "nox")
    assert len(centres) >= 0.5 * (len(maps.fq.x) - 1) * (len(maps.fq.y) - 1)
    r = evaluate(maps, centres)
    assert r["torque_err_pct"].max() <= 3.0
    assert r["nox_ppm"].max() <= 525.0


def test_above_the_nox_attainable_range_the_torque_is_still_delivered(maps):
    nodes, _ = envelope_points(maps, "limited")
    if not nodes:
        pytest.skip("the NOx limit is attainable up to full load everywhere")
    r = evaluate(maps, nodes)
    assert r["torque_err_pct"].max() <= 1.0 and r["air_lambda"].min() >= 1.4
    # least-NOx settings there: SOI at (or near) its retard limit
    assert r["soi_cad_atdc"].min() >= 9.0


def test_coarse_calibration_reproduces_the_committed_optimum_at_its_nodes(maps, coarse):
    full, crs = maps.doc, coarse.doc
    si = [full["settings"]["speeds_rpm"].index(n) for n in crs["settings"]["speeds_rpm"]]
    fj = [full["settings"]["fq_axis_mg"].index(f) for f in crs["settings"]["fq_axis_mg"]]
    for key in ("soi_cad_atdc", "vgt_pct", "torque_nm", "nox_ppm", "feasible", "lambda_ok"):
        a = np.array(full["raw_optimum"][key])[np.ix_(si, fj)]
        b = np.array(crs["raw_optimum"][key])
        if a.dtype == bool:
            assert (a == b).all(), key
        else:
            np.testing.assert_allclose(a, b, atol=2e-4, rtol=0, err_msg=key)
    assert crs["esm_params_sha256"] == full["esm_params_sha256"]


def test_coarse_maps_meet_the_limits_too(coarse):
    v = coarse.doc["verification"]
    assert v["grid_nodes"]["torque_err_pct_max"] <= 1.0 and v["grid_nodes"]["nox_ppm_max"] <= 500.0
    assert v["cell_centres"]["torque_err_pct_max"] <= 3.0
    assert v["cell_centres"]["nox_ppm_max"] <= 525.0


def test_committed_maps_follow_from_the_committed_optimum(maps):
    """Smoothing, repair and torque inversion re-run on the file's raw optimum give its maps."""
    doc = finish(Raw.from_doc(maps.doc["raw_optimum"]), FULL, log=lambda m: None)
    for name in ("fq_mg", "soi_cad_atdc", "vgt_pct", "t_man_ref_k"):
        assert doc["maps"][name]["y"] == maps.doc["maps"][name]["y"], name
        np.testing.assert_allclose(doc["maps"][name]["values"], maps.doc["maps"][name]["values"],
                                   atol=2e-4, rtol=0, err_msg=name)
    assert doc["hash"] == maps.hash
