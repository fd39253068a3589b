"""`engine-mpc bench graph`: one recorded lockstep run, measured from its bag and /proc."""
import json
import subprocess
import sys
from pathlib import Path

from engine_common.procgraph import isolated_env

BIN = Path(sys.executable).parent


def test_bench_graph_reports_startup_cycle_times_cpu_messages_and_the_latency_chain(domain_id):
    r = subprocess.run([str(BIN / "engine-mpc"), "bench", "graph", "--controller", "ecu",
                        "--cycles", "140", "--json"], env=isolated_env(domain_id),
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads(r.stdout)
    assert res["cycles"] == 140 and res["rc"] == 0
    assert 0 < res["startup_s"] < res["run_s"] < 300
    assert 0 < res["cycle_ms_median"] <= res["cycle_ms_p99"]
    nodes = set(res["cpu_ms_per_cycle"])
    assert {"engine_sim_node", "reference_node", "benchmark_ecu_node", "command_supervisor",
            "bag_recorder"} <= nodes, nodes
    assert all(v >= 0 for v in res["cpu_ms_per_cycle"].values())
    per = res["per_cycle"]
    assert per["/engine/measurement"]["messages"] > 0.99 and per["/engine/measurement"]["bytes"] > 100
    hops = res["latency_ms"]
    assert list(hops) == ["measurement k -> ecu command k+1",
                          "ecu command k+1 -> /engine/command k+1",
                          "/engine/command k+1 -> measurement k+1"]
    assert all(v > 0 for v in hops.values())
    # the hops of a cycle add up to (about) the cycle
    assert 0.5 * res["cycle_ms_median"] < sum(hops.values()) < 2.0 * res["cycle_ms_median"]
