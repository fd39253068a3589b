"""The real-time round trip across two hosts (docs/reliability.md, "Two hosts").

Two network namespaces joined by a veth pair stand for two machines (engine_common.netns). A
measurement goes out from host a, an echo on host b answers it with a command (the types and QoS
of the lockstep topics), and the round trip is timed, side by side with the same echo on host a
itself (loopback): the link's share is the difference. Then the real-time closed loop runs split
as the two-host test splits it (plant, supervisor, ECU, recorder on a; estimator and NMPC on b)
and its deadline misses and fallback cycles are counted, beside the same run on one host.

    python bench/bench_two_hosts.py [--pings 500] [--cycles 400] [--rtf 0.5]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ECHO = r"""
import sys, time, rclpy
from engine_common import msgs, qos
from engine_interfaces.msg import ActuatorCommand, EngineMeasurement
rclpy.init()
n = rclpy.create_node("rt_echo")
pub = n.create_publisher(ActuatorCommand, "/rt/command", qos.LOCKSTEP)
n.create_subscription(EngineMeasurement, "/rt/measurement",
                      lambda m: pub.publish(msgs.command(m.cycle + 1, 40.0, 4.0, 85.0, "echo")),
                      qos.LOCKSTEP)
t_end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < t_end:
    rclpy.spin_once(n, timeout_sec=0.05)
"""


def pings(prefix: list[str], env: dict, n: int) -> list[float]:
    """Round trips [ms] of n measurement -> command exchanges with an echo started under
    `prefix`, timed from this side (itself run under the host a prefix)."""
    code = r"""
import json, sys, time, rclpy
from engine_common import msgs, qos
from engine_interfaces.msg import ActuatorCommand
rclpy.init()
n = rclpy.create_node("rt_ping")
got = []
pub = n.create_publisher(__import__("engine_interfaces.msg", fromlist=["x"]).EngineMeasurement,
                         "/rt/measurement", qos.LOCKSTEP)
n.create_subscription(ActuatorCommand, "/rt/command", lambda m: got.append(m.cycle), qos.LOCKSTEP)
t0 = time.monotonic()
while (pub.get_subscription_count() == 0 or n.count_publishers("/rt/command") == 0) \
        and time.monotonic() - t0 < 30:
    rclpy.spin_once(n, timeout_sec=0.05)
for _ in range(20):
    rclpy.spin_once(n, timeout_sec=0.05)
out = []
for k in range(int(sys.argv[1])):
    t = time.perf_counter()
    pub.publish(msgs.measurement(k, 0.0, 1500.0, dict.fromkeys(msgs.MEASUREMENT_PHYSICS_FIELDS,
                                                                1.0), (40.0, 4.0, 85.0)))
    while k + 1 not in got and time.perf_counter() - t < 1.0:
        rclpy.spin_once(n, timeout_sec=0.001)
    if k + 1 in got:
        out.append(1e3 * (time.perf_counter() - t))
    time.sleep(0.01)
print(json.dumps(out))
"""
    echo = subprocess.Popen(prefix["b"] + [sys.executable, "-c", ECHO, "60"], env=env,
                            stderr=subprocess.DEVNULL)   # its shutdown at terminate is no news
    try:
        r = subprocess.run(prefix["a"] + [sys.executable, "-c", code, str(n)], env=env,
                           capture_output=True, text=True, timeout=120)
    finally:
        echo.terminate()
        echo.wait(10)
    if r.returncode != 0:
        raise SystemExit(f"ping failed: {r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def stats(ms: list[float]) -> dict:
    s = sorted(ms)
    return dict(n=len(s), median_ms=round(statistics.median(s), 3),
                p99_ms=round(s[max(0, int(0.99 * len(s)) - 1)], 3), max_ms=round(s[-1], 3))


def main() -> int:
    from engine_common import netns, topics
    from engine_common.bag import BagReader
    from engine_common.loopgraph import closed_loop_graph
    from engine_common.procgraph import isolated_env
    from engine_mpc.compare import run_outcome
    from engine_mpc.runner import start_point
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pings", type=int, default=500)
    ap.add_argument("--cycles", type=int, default=400)
    ap.add_argument("--rtf", type=float, default=0.5, help="real-time factor of the closed-loop "
                    "runs (0.5: the fault suite's, which this 2-core machine keeps up with)")
    args = ap.parse_args()
    why = netns.unavailable()
    if why:
        print(f"bench_two_hosts: {why}", file=sys.stderr)
        return 2
    domain = 150 + os.getpid() % 40
    env = dict(isolated_env(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
    out = {}
    with netns.Link() as link:
        same = {"a": link.prefix("a"), "b": link.prefix("a")}
        across = {"a": link.prefix("a"), "b": link.prefix("b")}
        out["loopback"] = stats(pings(same, env, args.pings))
        out["across_link"] = stats(pings(across, env, args.pings))
        work = Path(tempfile.mkdtemp(prefix="two_hosts_"))
        for name, on_b in (("realtime_loop_one_host", set()),
                           ("realtime_loop_across_link", {"state_estimator_node", "nmpc_node"})):
            g = closed_loop_graph("nmpc", "paper_1500", start_point("paper_1500", args.cycles),
                                  cycles=args.cycles, bag=str(work / name),
                                  plant=dict(mode="realtime", real_time_factor=args.rtf))
            t0 = time.monotonic()
            netns.run_split(link, g.nodes, on_b, domain + 1, log_dir=work / "logs" / name)
            r = BagReader(work / name)
            status = [m.msg for m in r.messages([topics.RUN_STATUS])][-1]
            out[name] = dict(cycles=args.cycles, real_time_factor=args.rtf,
                             misses=int(status.misses), fallback_cycles=int(status.fallback_cycles),
                             overruns=int(status.overruns), outcome=run_outcome(r)[1],
                             wall_s=round(time.monotonic() - t0, 1))
    out["machine"] = f"{platform.node()}, {os.cpu_count()} CPUs, {platform.python_version()}"
    out["date"] = time.strftime("%Y-%m-%d")
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
