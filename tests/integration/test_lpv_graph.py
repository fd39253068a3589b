"""The LPV-MPC in the closed-loop graph (plant, reference, LPV-MPC, the ECU as live fallback,
supervisor, recorder; one process each, lockstep): it answers every cycle as its pure core does
in a loop without DDS, a failed QP holds its last good command and the supervisor covers the
cycle with the ECU, and a damaged model file is refused at start-up."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from engine_common import topics
from engine_common.bag import BagReader
from engine_common.limits import FQ_MG, SOI_CAD_ATDC, VGT_PCT
from engine_common.procgraph import NodeSpec, ProcessGraph, isolated_env
from engine_mpc.runner import launch_file, start_point
from engine_sim_node.reference import load
from lpv_mpc_node.closed_loop import LpvLoop
from lpv_mpc_node.core import SCHEDULED
from lpv_mpc_node.model import CONTROLLER_MODEL, DEFAULT_MODEL, load_model

BIN = Path(sys.executable).parent
CYCLES = 150


def test_the_graph_answers_as_the_pure_core(tmp_path, domain_id):
    res = subprocess.run([str(BIN / "engine-mpc"), "run", "--controllers", "lpv", "--profiles",
                          "paper_1500", "--cycles", str(CYCLES), "--out", str(tmp_path),
                          "--no-compare"], env=isolated_env(domain_id), capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    r = BagReader(tmp_path / "paper_1500_lpv")
    cmds = r.by_cycle(topics.controller_command("lpv"))
    status = r.by_cycle(topics.controller_status("lpv"))
    assert sorted(cmds) == list(range(1, CYCLES + 1)) == sorted(status)
    assert not any(s.held for s in status.values()), [s.reason for s in status.values() if s.held]
    model = load_model(CONTROLLER_MODEL)       # the controller's default: the scheduled one
    assert {s.calibration for s in status.values()} == {model.identity()}
    for c in cmds.values():
        assert FQ_MG.contains(c.fq_mg) and SOI_CAD_ATDC.contains(c.soi_cad_atdc) \
            and VGT_PCT.contains(c.vgt_pct)
    # the same run of the pure cores, from the same start: the same commands
    prof = load("paper_1500", cycles=CYCLES)
    log = LpvLoop(model, SCHEDULED, prof, start_point("paper_1500", CYCLES)[1:]).run()
    graph_u = np.array([[cmds[k].fq_mg, cmds[k].soi_cad_atdc, cmds[k].vgt_pct]
                        for k in range(1, CYCLES + 1)])
    assert np.max(np.abs(graph_u - log["u"])) < 1e-9


def test_a_failed_qp_holds_and_the_ecu_covers_the_cycle(tmp_path, domain_id):
    bag = tmp_path / "bag"
    speed, fq, soi, vgt = start_point("paper_1500", 80)
    res = subprocess.run([str(BIN / "engine-mpc"), "launch", str(launch_file()),
                          "controller:=lpv", "profile:=paper_1500", "cycles:=80", f"bag:={bag}",
                          f"fq_mg:={fq!r}", f"soi_cad_atdc:={soi!r}", f"vgt_pct:={vgt!r}",
                          "--set", "lpv_mpc_node.fail_cycles=['40']"],
                         env=isolated_env(domain_id), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:] + res.stdout[-3000:]
    r = BagReader(bag)
    status = r.by_cycle(topics.controller_status("lpv"))
    assert status[40].held and "injected QP failure" in status[40].reason
    assert not any(s.held for k, s in status.items() if k != 40)
    own = r.by_cycle(topics.controller_command("lpv"))
    assert [own[40].fq_mg, own[40].soi_cad_atdc, own[40].vgt_pct] == \
        [own[39].fq_mg, own[39].soi_cad_atdc, own[39].vgt_pct]      # the last good one, held
    sup = r.in_effect(topics.SUPERVISOR_STATUS, [40])
    ecu = r.by_cycle(topics.controller_command("ecu"))
    applied = r.by_cycle(topics.COMMAND)
    assert sup[40].active == "ecu"
    assert (applied[40].fq_mg, applied[40].vgt_pct) == (ecu[40].fq_mg, ecu[40].vgt_pct)


def test_a_damaged_model_file_is_refused(tmp_path, domain_id):
    d = json.loads((DEFAULT_MODEL / "model.json").read_text())
    d["theta"][0][0] += 0.5
    (tmp_path / "model.json").write_text(json.dumps(d))
    spec = NodeSpec("lpv_mpc_node", "lpv_mpc_node", dict(lpv_model=str(tmp_path)))
    with ProcessGraph([spec], domain_id) as graph:
        codes = graph.wait(30.0)
        out = "\n".join(graph.output["lpv_mpc_node"])
    assert codes["lpv_mpc_node"] == 2
    assert "refused" in out and "do not match their recorded SHA-256" in out
