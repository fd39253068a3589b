"""The NMPC graph in real-time mode (plant on a wall-clock timer, zero-order hold): deadline
misses and held cycles at a speed and real-time factor, on this machine.

    python bench/bench_nmpc_realtime.py --rtf 1.0 --cycles 300 --budget-ms 30

Torque steps 200 <-> 280 N m every 50 cycles at 1800 rpm (66.7 ms per cycle at 1x), from the
steady state (40 mg, 4 CAD, 85 %). The unit test runs the same graph at half real time: what it
holds to account is the real-time machinery, this is what the machine achieves.
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

from engine_common import topics
from engine_common.loopgraph import closed_loop_graph
from engine_common.metrics import exec_time_ms
from engine_common.monitor import Collector
from engine_common.procgraph import ProcessGraph
from engine_interfaces.msg import ControllerStatus, EngineMeasurement

NMPC_STATUS = topics.controller_status("nmpc")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rtf", type=float, default=1.0, help="real-time factor (sim s per wall s)")
    ap.add_argument("--cycles", type=int, default=300)
    ap.add_argument("--speed-rpm", type=float, default=1800.0)
    ap.add_argument("--budget-ms", type=float, default=30.0)
    ap.add_argument("--domain-id", type=int, default=90)
    ap.add_argument("--solver", default="", help="the NMPC's solver (default: its own default)")
    a = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    with tempfile.TemporaryDirectory() as d:
        prof = Path(d) / "steps.csv"
        rows = ["cycle,torque_ref_nm,speed_rpm"] + [
            f"{k},{200.0 if (k // 50) % 2 == 0 else 280.0},{a.speed_rpm}"
            for k in range(a.cycles + 1)]
        prof.write_text("\n".join(rows) + "\n")
        specs = closed_loop_graph("nmpc", str(prof), (a.speed_rpm, 40.0, 4.0, 85.0),
                                  monitors=["bench"], plant=dict(mode="realtime",
                                                                 real_time_factor=a.rtf),
                                  node_params={"nmpc_node": dict(
                                      budget_ms=a.budget_ms,
                                      **({"solver": a.solver} if a.solver else {}))}).nodes
        listen = {topics.MEASUREMENT: EngineMeasurement, NMPC_STATUS: ControllerStatus}
        with Collector(a.domain_id, "bench", listen) as mon, ProcessGraph(specs, a.domain_id):
            status = mon.wait_done(60.0 + 3.0 * a.cycles * 120.0 / a.speed_rpm / a.rtf)
    if status is None:
        print("error: the run did not finish")
        return 1
    st = mon.by_cycle(NMPC_STATUS)
    ex = exec_time_ms([s.solve_time_ms for s in st.values()])
    out = {"solver": a.solver or "default", "speed_rpm": a.speed_rpm, "real_time_factor": a.rtf, "period_ms":
           1e3 * 120.0 / a.speed_rpm / a.rtf, "budget_ms": a.budget_ms, "cycles": a.cycles,
           "misses": int(status.misses), "held": sum(1 for s in st.values() if s.held),
           "missed_cycles": [m.cycle for m in mon.messages[topics.MEASUREMENT]
                             if "deadline" in m.reason],
           "solve_ms_mean": ex["mean"], "solve_ms_p99": ex["p99"], "solve_ms_max": ex["max"]}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
