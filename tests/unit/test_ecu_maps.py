"""Benchmark ECU core: table look-up, the map file's checks, and feed-forward commands."""
import copy
import math

import pytest
import yaml

from benchmark_ecu_node.ecu import BenchmarkEcu, Corrections
from benchmark_ecu_node.maps import (EcuMaps, MapError, Table2D, content_hash, default_maps_path,
                                     dump_doc, load_maps)
from engine_common.limits import FQ_MG, SOI_CAD_ATDC, VGT_PCT


@pytest.fixture(scope="module")
def maps():
    return load_maps()


@pytest.fixture
def doc():
    return yaml.safe_load(default_maps_path().read_text())


def test_lookup_returns_the_table_values_exactly_at_every_node(maps):
    for table in (maps.fq, maps.soi, maps.vgt, maps.t_man_ref):
        for i, x in enumerate(table.x):
            for j, y in enumerate(table.y):
                assert table(x, y) == table.values[i][j], (table.name, x, y)


def test_bilinear_between_nodes():
    t = Table2D("t", (0.0, 10.0), (0.0, 2.0), ((0.0, 4.0), (10.0, 30.0)))
    assert t(5.0, 1.0) == pytest.approx(0.25 * (0 + 4 + 10 + 30))
    assert t(2.5, 0.0) == pytest.approx(2.5)
    assert t(0.0, 0.5) == pytest.approx(1.0)
    assert t(10.0, 1.5) == pytest.approx(25.0)


def test_lookup_is_clamped_at_the_table_edges(maps):
    t = Table2D("t", (0.0, 10.0, 20.0), (0.0, 2.0), ((0.0, 4.0), (10.0, 30.0), (7.0, 8.0)))
    assert t(-100.0, -5.0) == 0.0
    assert t(1e9, 1e9) == 8.0
    assert t(-1.0, 1.0) == t(0.0, 1.0)
    assert t(25.0, 1.0) == t(20.0, 1.0)
    assert t(5.0, 99.0) == t(5.0, 2.0)
    fq = maps.fq
    assert fq(fq.x[0] - 300.0, fq.y[-1] + 500.0) == fq.values[0][-1]
    assert fq(fq.x[-1] + 300.0, fq.y[0] - 500.0) == fq.values[-1][0]


def test_committed_maps_lie_inside_the_actuator_box_and_have_a_matching_hash(maps, doc):
    assert maps.hash == doc["hash"] == content_hash(doc)
    for table, rng in ((maps.fq, FQ_MG), (maps.soi, SOI_CAD_ATDC), (maps.vgt, VGT_PCT)):
        assert all(rng.contains(v) for row in table.values for v in row)
    assert doc["settings"]["grid"] == "full"
    assert doc["constraints"]["nox_limit_ppm"] == 500.0 and doc["constraints"]["lambda_min"] == 1.4


def test_commands_are_feed_forward_and_in_bounds(maps):
    ecu = BenchmarkEcu(maps)
    assert ecu.calibration == maps.hash
    for n in (800.0, 1000.0, 1234.0, 1500.0, 2200.0, 2500.0):
        prev = -1.0
        for T in (0.0, 50.0, 120.0, 250.0, 320.0, 470.0, 900.0):
            fq, soi, vgt = ecu.command(n, T)
            assert FQ_MG.contains(fq) and SOI_CAD_ATDC.contains(soi) and VGT_PCT.contains(vgt)
            assert fq >= prev    # more torque demand never means less fuel
            prev = fq
            # no feedback: the measured manifold temperature changes nothing with corrections off
            assert ecu.command(n, T, t_man_k=400.0, p_amb_pa=70e3) == (fq, soi, vgt)


def test_intake_temperature_correction_retards_soi_when_the_charge_is_hotter(maps):
    base = BenchmarkEcu(maps)
    ecu = BenchmarkEcu(maps, Corrections(intake_temperature=True, soi_per_k=0.05))
    fq, soi, vgt = base.command(1500.0, 200.0)
    t_ref = maps.t_man_ref(1500.0, fq)
    assert ecu.command(1500.0, 200.0, t_man_k=t_ref) == pytest.approx((fq, soi, vgt))
    hot = ecu.command(1500.0, 200.0, t_man_k=t_ref + 20.0)
    assert hot[1] == pytest.approx(min(soi + 1.0, SOI_CAD_ATDC.hi)) and hot[0] == fq
    cold = ecu.command(1500.0, 200.0, t_man_k=t_ref - 20.0)
    assert cold[1] == pytest.approx(max(soi - 1.0, SOI_CAD_ATDC.lo))
    assert ecu.command(1500.0, 200.0, t_man_k=float("nan")) == pytest.approx((fq, soi, vgt))


def test_ambient_pressure_correction_caps_full_load_fuel_at_altitude(maps):
    base = BenchmarkEcu(maps)
    ecu = BenchmarkEcu(maps, Corrections(ambient_pressure=True))
    fq_full = base.command(1500.0, 2000.0)[0]
    assert fq_full == pytest.approx(maps.full_load_fq(1500.0))
    fq_alt = ecu.command(1500.0, 2000.0, p_amb_pa=0.8 * 101_325.0)[0]
    assert fq_alt == pytest.approx(0.8 * fq_full)
    part = base.command(1500.0, 150.0)
    assert ecu.command(1500.0, 150.0, p_amb_pa=0.8 * 101_325.0) == part   # part load untouched
    assert ecu.command(1500.0, 2000.0, p_amb_pa=101_325.0)[0] == fq_full


def _refused(tmp_path, doc, needle, rehash=True):
    path = tmp_path / "maps.yaml"
    if rehash:   # a consistent hash, so that the check under test is the one that refuses
        doc["hash"] = content_hash(doc)
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(MapError) as exc:
        load_maps(path)
    assert needle in str(exc.value), str(exc.value)
    return str(exc.value)


def test_incomplete_map_file_is_refused_naming_the_missing_map(tmp_path, doc):
    del doc["maps"]["vgt_pct"]
    _refused(tmp_path, doc, "missing map(s) vgt_pct")


def test_ragged_table_is_refused_naming_the_row(tmp_path, doc):
    doc["maps"]["soi_cad_atdc"]["values"][2].pop()
    msg = _refused(tmp_path, doc, "maps.soi_cad_atdc.values[2]")
    assert "expected" in msg


@pytest.mark.parametrize("edit,needle", [
    (lambda d: d["maps"]["fq_mg"]["x"].reverse(), "axis must increase strictly"),
    (lambda d: d["maps"]["fq_mg"]["values"][0].__setitem__(0, "ten"), "not a number"),
    (lambda d: d["maps"]["vgt_pct"]["values"][1].__setitem__(3, 140.0), "outside the actuator range"),
    (lambda d: d["maps"]["soi_cad_atdc"].pop("y"), "missing 'y'"),
    (lambda d: d.pop("full_load"), "missing 'full_load'"),
    (lambda d: d.__setitem__("format", "something/else"), "format must be"),
])
def test_malformed_map_file_is_refused_with_the_reason(tmp_path, doc, edit, needle):
    edit(doc)
    _refused(tmp_path, doc, needle)


def test_hand_edited_map_file_is_refused_by_its_hash(tmp_path, doc):
    doc["maps"]["soi_cad_atdc"]["values"][0][0] += 0.5
    _refused(tmp_path, doc, "content hash mismatch", rehash=False)


def test_unreadable_and_non_yaml_files_are_refused(tmp_path):
    with pytest.raises(MapError, match="cannot read"):
        load_maps(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("maps: [unclosed\n")
    with pytest.raises(MapError, match="not valid YAML"):
        load_maps(bad)


def test_written_file_round_trips_with_the_same_hash(tmp_path, doc):
    path = tmp_path / "copy.yaml"
    dump_doc(copy.deepcopy(doc), path)
    again = load_maps(path)
    assert again.hash == doc["hash"]
    assert again.fq.values == load_maps().fq.values
