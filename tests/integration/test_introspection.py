"""`engine-mpc topic|node|param` against live nodes: a real-time plant (25 cycles/s) with the
reference player and a fixed-command controller, on a profile long enough (20,000 cycles, 800 s)
that the run outlives the module on any machine: paper_1500 (59 s at this rate) ended before the
module's last echo on a machine whose tool calls took 3 s each."""
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from engine_common.procgraph import NodeSpec, ProcessGraph, isolated_env
from engine_sim_node.reference import Profile, load

# topic hz asserts the rate of a real-time graph
pytestmark = pytest.mark.wallclock

BIN = Path(sys.executable).parent


LONG_CYCLES = 20_000


@pytest.fixture(scope="module")
def live(new_domain, tmp_path_factory):
    domain = new_domain()
    base = load("paper_1500")
    profile = tmp_path_factory.mktemp("profile") / "long_1500.csv"
    Profile("long_1500", np.resize(base.torque_ref_nm, LONG_CYCLES + 1),
            np.full(LONG_CYCLES + 1, 1500.0)).to_csv(profile)
    specs = [
        NodeSpec("engine_sim_node", "engine_sim_node",
                 dict(mode="realtime", real_time_factor=2.0, initial_fq_mg=46.0,
                      command_source="fixed")),
        NodeSpec("reference_node", "reference_node", dict(profile=str(profile))),
        NodeSpec("fixed_command_node", "fixed_command_node", dict(fq_mg=46.0)),
    ]
    with ProcessGraph(specs, domain) as graph:
        # the graph is up once the controller's commands flow
        first = cli(domain, "topic", "echo", "/engine/command", "--once", "--timeout", "30",
                    timeout=45)
        assert first.returncode == 0, (first.stderr, graph.output)
        yield domain, graph


def cli(domain, *args, timeout=30):
    out = subprocess.run([str(BIN / "engine-mpc"), *args], env=isolated_env(domain),
                         capture_output=True, text=True, timeout=timeout)
    assert "Traceback" not in out.stderr, out.stderr
    return out


def test_topic_list_and_info(live):
    domain, _ = live
    out = cli(domain, "topic", "list", "-t")
    assert out.returncode == 0
    lines = out.stdout.splitlines()
    for line in ("/engine/measurement [engine_interfaces/msg/EngineMeasurement]",
                 "/engine/command [engine_interfaces/msg/ActuatorCommand]",
                 "/reference [engine_interfaces/msg/TorqueReference]",
                 "/clock [rosgraph_msgs/msg/Clock]"):
        assert line in lines, out.stdout
    assert lines == sorted(lines)
    info = cli(domain, "topic", "info", "-v", "/engine/measurement")
    assert info.returncode == 0
    assert info.stdout.startswith("Type: engine_interfaces/msg/EngineMeasurement\n\nPublisher count: 1\n")
    assert "Node name: engine_sim_node" in info.stdout and "Endpoint type: PUBLISHER" in info.stdout
    assert "Reliability: RELIABLE" in info.stdout and "Topic type hash: RIHS01_" in info.stdout
    assert "Subscription count: 2" in info.stdout   # reference and controller
    bad = cli(domain, "topic", "info", "/no/such", "--timeout", "1")
    assert bad.returncode == 1 and "Unknown topic '/no/such'" in bad.stderr


def test_topic_echo_once_and_field(live):
    domain, _ = live
    out = cli(domain, "topic", "echo", "/engine/measurement", "--once")
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert text.endswith("---\n")
    doc = yaml.safe_load(text.split("---\n")[0])
    assert list(doc)[:3] == ["header", "cycle", "speed_rpm"]
    assert set(doc["header"]) == {"stamp", "frame_id"} and set(doc["header"]["stamp"]) == {"sec", "nanosec"}
    assert doc["speed_rpm"] == 1500.0 and isinstance(doc["cycle"], int) and doc["fq_mg"] == 46.0
    assert "frame_id: ''" in text
    field = cli(domain, "topic", "echo", "/engine/command", "--once", "--field", "fq_mg")
    assert field.returncode == 0 and field.stdout == "46.0\n---\n"
    ref = cli(domain, "topic", "echo", "/reference", "--once")
    assert "torque_ref_preview_nm: []" in ref.stdout
    missing = cli(domain, "topic", "echo", "/no/such", "--once", "--timeout", "1")
    assert missing.returncode == 1 and "not found" in missing.stderr
    badfield = cli(domain, "topic", "echo", "/engine/command", "--once", "--field", "nope")
    assert badfield.returncode == 1 and "no field 'nope'" in badfield.stderr


def test_topic_hz(live):
    domain, _ = live
    out = cli(domain, "topic", "hz", "/engine/measurement", "--duration", "2.6")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    rates = [float(l.split(":")[1]) for l in lines if l.startswith("average rate: ")]
    assert len(rates) >= 2, out.stdout
    assert rates[-1] == pytest.approx(25.0, rel=0.1)     # 80 ms cycles at real-time factor 2
    stats = [l for l in lines if l.startswith("\tmin: ")]
    assert stats and " max: " in stats[-1] and "s std dev: " in stats[-1] and " window: " in stats[-1]


def test_node_list(live):
    domain, _ = live
    out = cli(domain, "node", "list")
    assert out.returncode == 0
    assert out.stdout.splitlines() == ["/engine_sim_node", "/fixed_command_node", "/reference_node"]


def test_param_list_get_set(live):
    domain, _ = live
    names = cli(domain, "param", "list", "/fixed_command_node").stdout.splitlines()
    assert "  fq_mg" in names and "  use_sim_time" in names
    get = cli(domain, "param", "get", "/fixed_command_node", "fq_mg")
    assert get.returncode == 0 and get.stdout.strip() == "Double value is: 46.0"
    ok = cli(domain, "param", "set", "/fixed_command_node", "vgt_pct", "90.5")
    assert ok.returncode == 0 and ok.stdout.strip() == "Set parameter successful"
    assert cli(domain, "param", "get", "/fixed_command_node", "vgt_pct", "--hide-type").stdout.strip() == "90.5"
    refused = cli(domain, "param", "set", "/fixed_command_node", "vgt_pct", "150.0")
    assert refused.returncode == 1 and "Setting parameter failed" in refused.stderr
    ro = cli(domain, "param", "set", "/reference_node", "profile", "paper_1200")
    assert ro.returncode == 1 and "read-only" in ro.stderr.lower()
    # what is read once at start-up refuses a change rather than answer success and ignore it
    for name, value in (("command_source", "rogue"), ("real_time_factor", "1.0")):
        r = cli(domain, "param", "set", "/engine_sim_node", name, value)
        assert r.returncode == 1 and "read-only" in r.stderr.lower(), (name, r.stderr)
    # a live one takes effect: the fixed command node sends the new VGT from the next cycle
    seen = cli(domain, "topic", "echo", "/engine/command", "--once", "--timeout", "10").stdout
    assert "vgt_pct: 90.5" in seen, seen
    gone = cli(domain, "param", "get", "/ghost_node", "x", "--timeout", "1")
    assert gone.returncode == 1 and "Node not found" in gone.stderr
