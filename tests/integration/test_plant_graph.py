"""Plant, reference and a fixed-command controller, each its own process, in lockstep."""
import math
import statistics

import pytest

from engine_common import topics
from engine_common.monitor import Collector
from engine_common.procgraph import NodeSpec, ProcessGraph
from engine_sim_node.demo import demo_graph

CYCLES = 220


def run_graph(domain_id, cycles=CYCLES, plant=None, fixed=None, timeout=120.0):
    specs = demo_graph("paper_1500", cycles, (46.0, 2.0, 85.0), 1500.0, extra_plant=plant,
                       extra_fixed=fixed, monitor="test_monitor")
    with Collector(domain_id, "test_monitor") as mon, ProcessGraph(specs, domain_id) as graph:
        status = mon.wait_done(timeout)
        codes = graph.wait(15.0)
        output = dict(graph.output)
    assert status is not None, f"run did not finish; plant said: {output['engine_sim_node'][-10:]}"
    return mon, status, codes, output


def assert_complete(mon, cycles):
    meas, refs, cmds = (mon.by_cycle(t) for t in (topics.MEASUREMENT, topics.REFERENCE,
                                                 topics.COMMAND))
    assert sorted(meas) == list(range(cycles + 1))
    assert sorted(refs) == list(range(1, cycles + 1))
    assert sorted(cmds) == list(range(1, cycles + 1))
    assert refs[cycles].final and not any(refs[k].final for k in range(1, cycles))
    for k in range(1, cycles + 1):   # measurement k ran at the speed of reference k
        assert meas[k].speed_rpm == refs[k].speed_rpm
    return meas


def test_lockstep_run_is_complete_and_reproducible(domain_id, new_domain):
    runs = []
    for d in (domain_id, new_domain()):
        mon, status, codes, output = run_graph(d)
        assert status.done and status.misses == 0 and status.rejected == 0 and status.reproducible
        assert status.cycles == CYCLES + 1
        # each node leaves once the run is over; one that did not says why in its output
        assert codes == {"engine_sim_node": 0, "reference_node": 0, "fixed_command_node": 0}, \
            {k: output.get(k, [])[-15:] for k, c in codes.items() if c != 0}
        meas = assert_complete(mon, CYCLES)
        assert all(math.isfinite(m.torque_nm) and not m.held for m in meas.values())
        runs.append([(m.torque_nm, m.p_man_pa, m.nox_ppm, m.header.stamp.sec,
                      m.header.stamp.nanosec) for _, m in sorted(meas.items())])
    assert runs[0] == runs[1]
    # sim time: cycle k ends at k * 120 / n
    last = runs[0][-1]
    assert last[3] + last[4] * 1e-9 == pytest.approx(CYCLES * 0.08, abs=1e-6)


def test_dropped_reply_is_recovered_by_the_resend(domain_id):
    mon, status, _, output = run_graph(domain_id, cycles=80, plant=dict(resend_period_s=0.3),
                                       fixed=dict(drop_cycles=["40"]))
    assert status.misses == 0 and status.rejected == 0
    assert_complete(mon, 80)
    resent = [m for m in mon.messages[topics.MEASUREMENT] if m.cycle == 39]
    assert len(resent) >= 2, "measurement 39 was not re-sent"
    assert resent[0].torque_nm == resent[1].torque_nm


def test_bad_commands_are_handled_and_the_graph_stays_up(domain_id):
    inject = ["20:nan", "30:inf", "40:out_of_range", "50:stale", "60:future", "70:conflicting"]
    mon, status, codes, _ = run_graph(domain_id, cycles=90, fixed=dict(inject=inject))
    assert codes["engine_sim_node"] == 0 and status.done
    meas = assert_complete(mon, 90)
    good = (46.0, 2.0, 85.0)
    for k in (20, 30):                       # rejected: last valid command held
        m = meas[k]
        assert m.rejected and m.held and "non-finite" in m.reason
        assert (m.fq_mg, m.soi_cad_atdc, m.vgt_pct) == good
    m = meas[40]                             # clamped into the box
    assert m.clamped and not m.rejected and (m.fq_mg, m.soi_cad_atdc, m.vgt_pct) == (80.0, -2.0, 70.0)
    for k, word in ((50, "stale"), (60, "future")):
        m = meas[k]
        assert m.rejected and not m.held and word in m.reason, (k, m.reason)
        assert (m.fq_mg, m.soi_cad_atdc, m.vgt_pct) == good
    # the second, different command for cycle 70 arrives after the first: the plant reports it in
    # measurement 70 if it was still waiting for reference 70, else in 71 (as stale)
    late = [k for k in (70, 71) if meas[k].rejected]
    assert len(late) == 1 and "70" in meas[late[0]].reason
    assert (meas[70].fq_mg, meas[70].soi_cad_atdc, meas[70].vgt_pct) == good
    assert status.rejected == 5 and meas[90].rejected_count == 5
    assert not any(meas[k].rejected for k in set(meas) - {20, 30, 50, 60, *late})


@pytest.mark.wallclock
def test_realtime_mode_runs_at_the_configured_rate(domain_id):
    # 1500 rpm: 80 ms per cycle; at a real-time factor of 2 the plant steps every 40 ms
    mon, status, _, out = run_graph(domain_id, cycles=75,
                                    plant=dict(mode="realtime", real_time_factor=2.0))
    assert status.done and status.mode == "realtime"
    arrivals = [t for t, m in zip(mon.arrival[topics.MEASUREMENT], mon.messages[topics.MEASUREMENT])
                if m.cycle >= 1]
    periods = [b - a for a, b in zip(arrivals, arrivals[1:])]
    assert statistics.mean(periods) == pytest.approx(0.040, rel=0.05)
    assert status.misses <= 3, (f"{status.misses} deadline misses for a controller that answers "
                                f"at once; plant: {[l for l in out['engine_sim_node'] if 'WARN' in l][:12]}")


@pytest.mark.wallclock
def test_realtime_start_survives_a_lost_first_answer(domain_id):
    # the clock starts with the first command: if that answer is lost (or measurement 0 reached
    # a listener whose match lagged), the plant re-sends measurement 0 as lockstep does
    mon, status, _, _ = run_graph(domain_id, cycles=20, timeout=30.0, fixed=dict(drop_cycles=["1"]),
                                  plant=dict(mode="realtime", real_time_factor=2.0))
    assert status.done and status.cycles == 21 and status.misses == 0, status
    assert len([m for m in mon.messages[topics.MEASUREMENT] if m.cycle == 0]) >= 2


def test_startup_aborts_naming_the_missing_node(domain_id, tmp_path):
    # parameters from a ROS 2 params file, as a user would pass them
    params = tmp_path / "plant.yaml"
    params.write_text("/**/engine_sim_node:\n  ros__parameters:\n    startup_timeout_s: 3.0\n"
                      "    expected_nodes: [reference_node, ghost_node]\n")
    plant = NodeSpec("engine_sim_node", "engine_sim_node", params_file=str(params))
    with ProcessGraph([plant], domain_id) as graph:
        codes = graph.wait(30.0)
        out = "\n".join(graph.output["engine_sim_node"])
    assert codes["engine_sim_node"] == 1
    assert "ghost_node" in out and "reference_node" in out


def test_reference_node_refuses_a_malformed_profile(domain_id, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("cycle,torque_ref_nm,speed_rpm\n0,100,1500\n1,oops,1500\n")
    with ProcessGraph([NodeSpec("reference_node", "reference_node", dict(profile=str(bad)))],
                      domain_id) as graph:
        codes = graph.wait(30.0)
        out = "\n".join(graph.output["reference_node"])
    assert codes["reference_node"] == 2
    assert "bad.csv:3" in out


@pytest.mark.wallclock
def test_realtime_plant_stall_is_an_overrun_not_a_burst_of_catch_up_steps(domain_id):
    """SIGSTOP of the plant itself for 0.4 s (5 cycles at 80 ms): it counts one overrun, apart
    from the controller's misses, and restarts its schedule rather than stepping the lost cycles
    back to back."""
    import os
    import re
    import signal
    import time
    specs = demo_graph("paper_1500", 70, (46.0, 2.0, 85.0), 1500.0,
                       extra_plant=dict(mode="realtime", real_time_factor=1.0),
                       monitor="test_monitor")
    with Collector(domain_id, "test_monitor") as mon, ProcessGraph(specs, domain_id) as graph:
        assert mon.spin_until(lambda: any(m.cycle >= 30 for m in
                                          mon.messages[topics.MEASUREMENT]), 60)
        pid = graph.procs["engine_sim_node"].pid
        os.kill(pid, signal.SIGSTOP)
        time.sleep(0.4)
        os.kill(pid, signal.SIGCONT)
        status = mon.wait_done(60)
        graph.wait(15.0)
        log = "\n".join(graph.output["engine_sim_node"])
    assert status is not None and status.done and status.outcome == "degraded", status
    assert status.overruns == 1, status
    assert "behind its schedule" in log and "schedule restarted" in log
    # misses are the controller's, counted apart: none from the plant's own stall (a start-up
    # miss or two on this machine is the sibling test's business)
    missed = [int(c) for c in re.findall(r"deadline miss at cycle (\d+)", log)]
    assert status.misses == len(missed) and not [c for c in missed if c >= 30], missed
    arrivals = [t for t, m in zip(mon.arrival[topics.MEASUREMENT],
                                  mon.messages[topics.MEASUREMENT]) if m.cycle >= 1]
    gaps = [b - a for a, b in zip(arrivals, arrivals[1:])]
    stall = max(range(len(gaps)), key=gaps.__getitem__)
    assert gaps[stall] > 0.3
    # after the stall: no catch-up burst (every step at least half a period after the last)
    assert min(gaps[stall + 1:]) > 0.040, gaps[stall + 1:stall + 6]
