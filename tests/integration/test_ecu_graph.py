"""Plant, reference and benchmark ECU, each its own process, in lockstep on the paper profiles."""
import pytest

from benchmark_ecu_node.closed_loop import run
from benchmark_ecu_node.ecu import BenchmarkEcu
from benchmark_ecu_node.maps import load_maps
from engine_common.limits import FQ_MG, SOI_CAD_ATDC, VGT_PCT
from engine_common.procgraph import NodeSpec, ProcessGraph

CYCLES = 200   # shortened; the full 1476-cycle runs are reported in docs/ecu.md


@pytest.mark.parametrize("profile", ["paper_1500", "paper_1200"])
def test_ecu_closed_loop_completes_with_every_command_in_bounds(domain_id, profile):
    maps = load_maps()
    res = run(domain_id, profile, CYCLES, timeout=180.0)
    assert res.status is not None, res.output["engine_sim_node"][-10:]
    assert res.status.done and res.status.misses == 0 and res.status.rejected == 0
    assert res.codes == {"engine_sim_node": 0, "reference_node": 0, "benchmark_ecu_node": 0,
                         "command_supervisor": 0}
    assert sorted(res.measurements) == list(range(CYCLES + 1))
    assert sorted(res.commands) == list(range(1, CYCLES + 1))
    ecu = BenchmarkEcu(maps)
    for k, cmd in res.commands.items():
        assert cmd.source == "ecu"
        assert FQ_MG.contains(cmd.fq_mg) and SOI_CAD_ATDC.contains(cmd.soi_cad_atdc) \
            and VGT_PCT.contains(cmd.vgt_pct), (k, cmd)
        ref = res.references[k]     # pure feed-forward on reference k
        assert (cmd.fq_mg, cmd.soi_cad_atdc, cmd.vgt_pct) == ecu.command(ref.speed_rpm,
                                                                         ref.torque_ref_nm)
        m = res.measurements[k]
        assert not (m.clamped or m.held or m.rejected), (k, m.reason)
    # the calibration is named at start-up and in every status
    out = "\n".join(res.output["benchmark_ecu_node"])
    assert f"calibration {maps.hash}" in out
    assert sorted(res.statuses) == list(range(1, CYCLES + 1))
    assert {s.calibration for s in res.statuses.values()} == {maps.hash}
    assert all(0.0 < s.solve_time_ms < 5.0 and s.controller == "ecu" for s in res.statuses.values())
    s = res.summary()
    assert s["load_error_pct"] < 5.0 and s["avg_nox_ppm"] < 600.0


def test_ecu_node_refuses_a_broken_map_file(domain_id, tmp_path):
    bad = tmp_path / "maps.yaml"
    bad.write_text("format: engine-mpc/ecu-maps/1\nhash: x\nsettings: {}\nfull_load: {}\n"
                   "maps: {fq_mg: {x: [1, 2], y: [1, 2], values: [[10, 10], [10, 10]]}}\n")
    spec = NodeSpec("benchmark_ecu_node", "benchmark_ecu_node", dict(maps_file=str(bad)))
    with ProcessGraph([spec], domain_id) as graph:
        codes = graph.wait(30.0)
        out = "\n".join(graph.output["benchmark_ecu_node"])
    assert codes["benchmark_ecu_node"] == 2
    assert "maps refused" in out and "missing map(s) soi_cad_atdc, vgt_pct, t_man_ref_k" in out
