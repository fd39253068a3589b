"""The live view: a lockstep closed loop with the Foxglove bridge, watched by a real WebSocket
client (the `websockets` library, the SDK's subprotocol), against the run's own bag."""
import socket
import subprocess
import time

import pytest
from rclpy.serialization import deserialize_message

from engine_common import topics
from engine_common.bag import BagReader
from engine_common.bag.typesupport import message_class
from engine_common.loopgraph import LIVE, closed_loop_graph
from engine_common.monitor import Collector
from engine_common.procgraph import NodeSpec, ProcessGraph
from engine_interfaces.msg import EngineMeasurement
from engine_mpc.runner import start_point
from live_bridge_node.client import Client, bridge_takes

CYCLES = 200
PROFILE = "paper_1500"
WANTED = (topics.MEASUREMENT, topics.COMMAND, topics.REFERENCE)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(pred, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def graph(bag, live=None):
    return closed_loop_graph("ecu", PROFILE, start_point(PROFILE, CYCLES), cycles=CYCLES,
                             bag=str(bag), monitors=["live_gate"], live=live).nodes


def run(domain, bag, live=None, clients=()):
    """One run; the plant waits for the gate, and the gate opens once every client has
    subscribed to the wanted topics (so they hear cycle 0)."""
    t0 = time.monotonic()
    with ProcessGraph(graph(bag, live), domain) as g:
        started = []
        if live is not None:
            wait_for(lambda: any("live view on ws://" in line for line in g.output[LIVE]), 60,
                     "the bridge's server")
            started = [c.start() for c in clients]
            wait_for(lambda: all(c.subscribed >= set(WANTED) or c.error for c in started), 60,
                     "the clients' subscriptions")
            bridge_takes(domain, WANTED)
        with Collector(domain, "live_gate", listen={topics.MEASUREMENT: EngineMeasurement}) as gate:
            status = gate.wait_done(180)
        codes = g.wait(20)
        out = dict(g.output)
    for c in started:
        c.stop()
    return status, codes, out, time.monotonic() - t0


@pytest.fixture(scope="module")
def live_run(tmp_path_factory, new_domain):
    work = tmp_path_factory.mktemp("live")
    port = free_port()
    watcher, staller = Client(port, until=WANTED), Client(port, until=WANTED, stall_s=3.0)
    status, codes, out, _ = run(new_domain(), work / "live", dict(host="127.0.0.1", port=port),
                                [watcher, staller])
    plain = run(new_domain(), work / "plain")
    return work, status, codes, out, watcher, staller, plain


def test_the_client_sees_the_bags_schemas_and_every_measurement(live_run):
    work, status, codes, out, watcher, staller, _ = live_run
    assert status is not None and status.done and status.outcome == "done", status
    assert codes[LIVE] == 0, out[LIVE]
    assert watcher.error is None, watcher.error
    bag = BagReader(work / "live")
    advertised = {c["topic"]: c for c in watcher.channels.values()}
    for t in WANTED:
        c = advertised[t]
        assert (c["encoding"], c["schemaEncoding"]) == ("cdr", "ros2msg")
        assert (c["schemaName"], c["schema"]) == (bag.topics[t].type, bag.topics[t].definition)
    cls = message_class(bag.topics[topics.MEASUREMENT].type)
    got = {}
    for topic, log_time, payload in watcher.frames:
        if topic == topics.MEASUREMENT:
            m = deserialize_message(payload, cls)
            got.setdefault(m.cycle, (m, log_time))
    recorded = bag.by_cycle(topics.MEASUREMENT)
    assert sorted(got) == list(range(CYCLES + 1)) == sorted(recorded)
    for k, (m, log_time) in got.items():
        assert m == recorded[k], k
        # sent with its sim-time stamp
        assert log_time == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec


def test_the_bridge_changes_no_result_and_a_stalled_client_stalls_nothing(live_run):
    work, status, codes, out, watcher, staller, plain = live_run
    # the stalled client read nothing for 3 s and left mid-run; the run went on
    assert staller.error is None and staller.subscribed >= set(WANTED)
    assert all(c == 0 for c in codes.values()), codes
    p_status, p_codes, _, _ = plain
    assert p_status.done and all(c == 0 for c in p_codes.values())
    live, ref = (BagReader(work / n) for n in ("live", "plain"))
    a, b = live.by_cycle(topics.MEASUREMENT), ref.by_cycle(topics.MEASUREMENT)
    assert sorted(a) == sorted(b) == list(range(CYCLES + 1))
    assert all(a[k] == b[k] for k in a)            # lockstep: equal to the last bit
    a, b = live.by_cycle(topics.COMMAND), ref.by_cycle(topics.COMMAND)
    assert sorted(a) == sorted(b)
    for k in a:   # each run signs with its own key: the tags differ, the commands must not
        assert (a[k].header, a[k].fq_mg, a[k].soi_cad_atdc, a[k].vgt_pct, a[k].source) == \
            (b[k].header, b[k].fq_mg, b[k].soi_cad_atdc, b[k].vgt_pct, b[k].source), k


def bridge_alone(port, host=None):
    params = dict(port=port, **({"host": host} if host else {}))
    return NodeSpec(LIVE, LIVE, params, package="live_bridge_node")


def test_a_port_in_use_is_refused_in_one_line(domain_id):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with ProcessGraph([bridge_alone(port)], domain_id) as g:
            codes = g.wait(30)
            out = "\n".join(g.output[LIVE])
    assert codes[LIVE] == 2, out
    assert f"cannot serve the live view on 127.0.0.1:{port}" in out and "in use" in out
    assert "Traceback" not in out


def other_address() -> str | None:
    """An IPv4 address of this machine that is not loopback, if it has one."""
    out = subprocess.run(["ip", "-4", "-o", "addr", "show"], capture_output=True, text=True)
    for line in out.stdout.splitlines():
        addr = line.split()[3].split("/")[0]
        if not addr.startswith("127."):
            return addr
    return None


def test_it_listens_on_localhost_only_unless_told(domain_id):
    addr = other_address()
    if addr is None:
        pytest.skip("this machine has no non-loopback IPv4 address to try")
    port = free_port()
    with ProcessGraph([bridge_alone(port)], domain_id) as g:
        wait_for(lambda: any("live view on ws://127.0.0.1" in line for line in g.output[LIVE]), 30,
                 "the bridge's server")
        with socket.create_connection(("127.0.0.1", port), timeout=5):
            pass                                  # reachable on loopback
        with pytest.raises(ConnectionRefusedError):
            socket.create_connection((addr, port), timeout=5).close()


@pytest.mark.parametrize("command", [["run", "--live", "--cycles", "5", "--controllers", "ecu"],
                                     ["demo", "--live", "--cycles", "5"]])
def test_run_and_demo_refuse_a_busy_live_port_before_starting(command, tmp_path):
    import sys
    from pathlib import Path
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        out = subprocess.run([str(Path(sys.executable).parent / "engine-mpc"), *command,
                              "--live-port", str(port)], cwd=tmp_path, capture_output=True,
                             text=True, timeout=120)
    assert out.returncode == 2, out.stderr
    assert f"cannot serve on 127.0.0.1:{port}" in out.stderr and "--live-port" in out.stderr
    assert "Traceback" not in out.stderr and not (tmp_path / "bags").exists()


@pytest.mark.wallclock
def test_a_stopped_bridge_never_slows_a_real_time_run(domain_id, tmp_path):
    """The bridge stopped (SIGSTOP) for 2 s at cycle 20 of a 1x real-time run, a client
    watching: the loop keeps its pace (a listener hears the measurements of the stall), misses
    no deadline, and the bag is whole. Over shared memory a stopped peer could hold the writers
    that sent to it."""
    import os
    import signal
    port, cycles = free_port(), 100
    nodes = closed_loop_graph("ecu", PROFILE, start_point(PROFILE, cycles), cycles=cycles,
                              bag=str(tmp_path / "rt"), monitors=["live_gate"],
                              live=dict(host="127.0.0.1", port=port),
                              plant=dict(mode="realtime", real_time_factor=1.0)).nodes
    client = None
    with ProcessGraph(nodes, domain_id) as g:
        wait_for(lambda: any("live view on ws://" in line for line in g.output[LIVE]), 60,
                 "the bridge's server")
        client = Client(port, until=WANTED).start()
        wait_for(lambda: client.subscribed >= set(WANTED) or client.error, 60,
                 "the client's subscriptions")
        bridge_takes(domain_id, WANTED)
        listen = {topics.MEASUREMENT: EngineMeasurement}
        with Collector(domain_id, "live_gate", listen=listen) as gate:
            assert gate.spin_until(lambda: len(gate.messages[topics.MEASUREMENT]) >= 20, 60)
            os.kill(g.procs[LIVE].pid, signal.SIGSTOP)
            stopped_at = time.monotonic()
            try:
                gate.spin_until(lambda: False, 2.0)
            finally:
                os.kill(g.procs[LIVE].pid, signal.SIGCONT)
            status = gate.wait_done(60)
            arrivals = list(gate.arrival[topics.MEASUREMENT])
        codes = g.wait(20)
        out = dict(g.output)
    client.stop()
    during = [t for t in arrivals if stopped_at <= t <= stopped_at + 2.0]
    assert status is not None and status.done and status.misses == 0, status
    assert len(during) >= 20, (len(during), out["engine_sim_node"][-5:])   # 25 at its pace
    assert all(c == 0 for c in codes.values()), codes
    recorded = BagReader(tmp_path / "rt").by_cycle(topics.MEASUREMENT)
    assert sorted(recorded) == list(range(cycles + 1))
    assert client.error is None, client.error
