"""`engine-mpc bench pareto`: fronts, equal-fuel interpolation, and the loops behind the points
are the graph's runs (a point at a controller's default weights equals its reference bag)."""
import math

import pytest

from engine_common import topics
from engine_common.bag import BagReader
from engine_common.metrics import run_summary
from engine_mpc.pareto import (Job, _horizons, equal_fuel, front, label, nox_at, plan,
                               run_point)
from engine_mpc.reproduce import REPO
from lpv_mpc_node.core import SCHEDULED
from nmpc_node.config import config_of


def pt(fq, nox, err=1.0, **kw):
    return dict(avg_fq_mg=fq, avg_nox_ppm=nox, load_error_pct=err, **kw)


def test_the_front_keeps_what_nothing_beats_inside_the_load_error_bar():
    pts = [pt(34.0, 300), pt(33.0, 400), pt(33.5, 420), pt(35.0, 250), pt(34.5, 200, err=1.6),
           pt(35.5, 260)]
    fr = front(pts, 1.5)
    assert [(p["avg_fq_mg"], p["avg_nox_ppm"]) for p in fr] == [(33.0, 400), (34.0, 300),
                                                                 (35.0, 250)]
    assert front([pt(33.0, 400, err=2.0)], 1.5) == []


def test_nox_is_interpolated_on_a_front_and_never_extrapolated():
    fr = [pt(33.0, 400), pt(34.0, 300)]
    assert nox_at(fr, 33.5) == pytest.approx(350.0)
    assert nox_at(fr, 33.0) == 400.0
    assert math.isnan(nox_at(fr, 32.9)) and math.isnan(nox_at(fr, 34.1))
    assert math.isnan(nox_at([], 33.0))


def test_equal_fuel_compares_at_the_reference_fronts_fuel_and_at_the_ecus():
    ref = [pt(33.0, 400), pt(34.0, 300), pt(36.0, 200)]
    better = [pt(32.5, 405), pt(35.0, 225)]        # 10 % below the reference at 33 and 34 mg
    rows = {r["variant"]: r for r in equal_fuel({"lpv": ref, "nmpc": better},
                                                pt(33.5, 500, err=0.3), reference="lpv",
                                                margin_pct=0.0)}
    nm = rows["nmpc"]
    # at 33 mg: 405 - (0.5/2.5) 180 = 369 against 400; at 34 mg: 297 against 300; 36 mg: out
    assert nm["vs_reference_pct"] == [round(100 * (369 / 400 - 1), 2),
                                      round(100 * (297 / 300 - 1), 2)]
    assert nm["nox_at_ecu_fuel_ppm"] == pytest.approx(405 - 180 * 1.0 / 2.5)
    assert nm["vs_ecu_at_its_fuel_pct"] == pytest.approx(100 * (333 / 500 - 1))
    assert "vs_reference_pct" not in rows["lpv"]
    # the fuel bar's margin: the ECU's fuel + 0.5 %
    margin = equal_fuel({"nmpc": better}, pt(33.5, 500), reference="lpv")[0]
    assert margin["nox_at_ecu_fuel_ppm"] == pytest.approx(nox_at(better, 33.5 * 1.005))


def test_the_plan_and_refused_horizons():
    jobs = plan(["paper_1500"], ["lpv_speed", "nmpc"], [(5, 1), (10, 2)], [0.1, 0.2], [0.2],
                [1.0], [1.0, 2.0])
    assert sum(j.controller == "ecu" for j in jobs) == 1
    assert sorted({j.variant for j in jobs}) == ["ecu", "lpv_speed", "nmpc", "nmpc_P10_M2"]
    lpv = [j for j in jobs if j.controller == "lpv_speed"]      # P 5, M 1, its own w_torque
    assert len(lpv) == 4 and {j.w_torque for j in lpv} == {1.0, 2.0}
    assert {j.variant for j in plan(["paper_1500"], ["lpv"], [(5, 1)], [0.1], [0.2], [1.0],
                                    lpv_horizons=[(5, 2)])} == {"ecu", "lpv_P5_M2"}
    assert {j.w_torque for j in jobs if j.controller == "nmpc"} == {1.0}
    assert _horizons("5x1,15x3") == [(5, 1), (15, 3)]
    for bad in ("5", "5x6", "x1", "10x0"):
        with pytest.raises(ValueError, match="PxM"):
            _horizons(bad)


def _own(controller: str) -> Job:
    """The point of a main-job controller at its own configuration."""
    if controller == "ecu":
        return Job("paper_1500", "ecu")
    if controller == "lpv":        # the controller `lpv` runs the scheduled model
        c = SCHEDULED
        return Job("paper_1500", "lpv_speed", c.w_nox, c.w_fq, c.w_torque, c.horizon,
                   c.control_horizon)
    c = config_of(controller)
    return Job("paper_1500", controller, c.w_nox, c.w_fq, c.w_torque, c.horizon,
               c.control_horizon)


@pytest.mark.parametrize("controller", ["ecu", "lpv", "nmpc", "nmpc_speed"])
def test_a_point_at_the_default_weights_is_the_reference_bags_run(controller):
    """The fronts are made in the pure-core loops: at a controller's own configuration the
    loop's figures are those of the graph's recorded run."""
    row = run_point(_own(controller))
    bag = BagReader(REPO / "bags" / "reference" / f"paper_1500_{controller}")
    s = run_summary(bag.by_cycle(topics.MEASUREMENT), bag.by_cycle(topics.REFERENCE),
                    bag.by_cycle(topics.controller_status(controller)))
    for key in ("avg_fq_mg", "avg_nox_ppm", "cum_nox_ppm", "load_error_pct"):
        assert row[key] == pytest.approx(s[key], rel=1e-12), key


def test_fronts_are_named_with_their_horizon():
    assert label("nmpc") == "LSTM-NMPC (paper model)"
    assert label("nmpc_speed_P10_M2") == "LSTM-NMPC (speed-aware), P 10, M 2"
    assert label(Job("paper_1500", "lpv_speed", 0.1, 0.2, 1.0, 10, 2).variant) == \
        "LPV-MPC (scheduled on speed), P 10, M 2"
