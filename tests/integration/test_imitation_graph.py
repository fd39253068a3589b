"""The imitation controller in a multi-process lockstep graph with the plant."""
import numpy as np
import pytest

from engine_common import topics
from engine_common.limits import FQ_MG, SOI_CAD_ATDC, VGT_PCT
from engine_common.metrics import load_error_pct
from imitation_node.graphs import run_graph
from imitation_node.policy import DEFAULT_POLICY, load_policy

CYCLES = 200


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    """The committed policy; without one, a random policy (the graph must run all the same)."""
    if (DEFAULT_POLICY / "policy.json").exists():
        return DEFAULT_POLICY, True
    import torch

    from imitation_node.policy import PolicyArchitecture, PolicyArtifact
    from imitation_node.torch_policy import TorchPolicy
    torch.manual_seed(0)
    net = TorchPolicy(PolicyArchitecture()).double()
    art = PolicyArtifact(PolicyArchitecture(), np.array([230.0, 0.0, 350.0, 1.8e5, 1500.0]),
                         np.array([60.0, 25.0, 120.0, 3e4, 170.0]), np.array([45.0, 4.0, 85.0]),
                         np.array([10.0, 3.0, 8.0]), net.export())
    return art.save(tmp_path_factory.mktemp("policy") / "p"), False


def test_imitation_graph_runs_with_commands_in_bounds(domain_id, policy):
    folder, trained = policy
    m, by, run = run_graph("imitation", "paper_1500", CYCLES, domain_id, timeout_s=300.0,
                           policy=str(folder))
    assert run.misses == 0 and run.rejected == 0 and run.cycles == CYCLES + 1
    cmds, status = by[topics.COMMAND], by[topics.IMITATION_STATUS]
    assert sorted(cmds) == list(range(1, CYCLES + 1)) == sorted(status)
    for c in cmds.values():
        assert c.source == "imitation"
        assert FQ_MG.contains(c.fq_mg) and SOI_CAD_ATDC.contains(c.soi_cad_atdc) \
            and VGT_PCT.contains(c.vgt_pct)
    ident = load_policy(folder).identity
    assert all(s.calibration == ident and s.controller == "imitation" for s in status.values())
    assert all(0.0 < s.solve_time_ms < 50.0 for s in status.values())
    assert all(s.clipped == ("clipped" in s.reason) for s in status.values())
    meas = by[topics.MEASUREMENT]
    assert not any(meas[k].held or meas[k].rejected for k in range(1, CYCLES + 1))
    if trained:   # the trained clone tracks the load (the NMPC's own bar is 2.5 % on the full run)
        refs = by[topics.REFERENCE]
        err = load_error_pct([meas[k].torque_nm for k in range(1, CYCLES + 1)],
                             [refs[k].torque_ref_nm for k in range(1, CYCLES + 1)])
        assert err <= 6.0, err
        assert np.isfinite(m["avg_nox_ppm"])
