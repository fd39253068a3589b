"""A controller added as docs/design.md ("Adding a controller") says: its own package (a pure
core, a node on LockstepController, a ControllerSpec in the entry-point group
`engine-mpc.controllers`, the launch file of its nodes in its share), and no file outside it
changed: closed_loop.launch.yaml runs it as it is. It runs in the closed loop, is recorded, and
`compare` tabulates it under its label."""
import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from engine_common import auth
from ros_tools import launch
from engine_common.bag import BagReader
from engine_common.loopgraph import closed_loop_graph, controllers
from engine_mpc.runner import launch_file

CYCLES = 40
START = (1500.0, 44.0, 4.0, 85.0)

CORE = '''
"""A proportional torque controller (no rclpy): FQ moves with the torque error."""
class ToyCore:
    def __init__(self, gain=0.1):
        self.gain = gain

    def step(self, torque_nm, torque_ref_nm, fq_mg):
        return (fq_mg + self.gain * (torque_ref_nm - torque_nm), 4.0, 85.0)
'''
NODE = '''
"""toy_controller_node: ToyCore on the controller scaffold."""
from engine_common import topics
from engine_common.controller import Control, LockstepController, Stream
from engine_common.graph import run_node
from engine_common.limits import clamp_command
from engine_interfaces.msg import EngineMeasurement, TorqueReference

from .core import ToyCore


class ToyNode(LockstepController):
    def __init__(self):
        super().__init__("toy_controller_node", "toy", {
            "measurement": Stream(topics.MEASUREMENT, EngineMeasurement, 1),
            "reference": Stream(topics.REFERENCE, TorqueReference, 0)}, what="toy")
        self.core = ToyCore()
        self.calibration = "toy-1"
        self.start_lockstep()

    def compute(self, cycle, inputs):
        m, r = inputs["measurement"], inputs["reference"]
        u, notes = clamp_command(self.core.step(m.torque_nm, r.torque_ref_nm, m.fq_mg))
        return Control(u, 1 if notes else 0, "; ".join(notes), dict(solve_time_ms=0.001))


def main(args=None):
    return run_node(ToyNode, args, prog="toy_controller_node", description="toy")
'''
SPEC = '''
from engine_common.loopgraph import ControllerNode, ControllerSpec

TOY = ControllerSpec(name="toy", label="Toy P-controller", package="toyctl",
                     nodes=(ControllerNode("toy_controller_node", "toy_controller_node"),),
                     in_main_job=False, order=50)
'''
FRAGMENT = '''
launch:
- arg: {name: respawn, default: "false"}
- arg: {name: respawn_delay, default: "0"}
- node:
    pkg: toyctl
    exec: toy_controller_node
    name: toy_controller_node
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
'''


@pytest.fixture
def toy_installed(tmp_path, monkeypatch):
    """The package laid out as pip would install it: the module, its dist-info with the entry
    points, and its console script."""
    site, bin_dir = tmp_path / "site", tmp_path / "bin"
    pkg = site / "toyctl"
    pkg.mkdir(parents=True)
    bin_dir.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "core.py").write_text(CORE)
    (pkg / "node.py").write_text(NODE)
    (pkg / "spec.py").write_text(SPEC)
    info = site / "toyctl-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toyctl\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text(
        "[console_scripts]\ntoy_controller_node = toyctl.node:main\n\n"
        "[engine-mpc.controllers]\ntoy = toyctl.spec:TOY\n")
    exe = bin_dir / "toy_controller_node"
    exe.write_text(f"#!{sys.executable}\nimport sys\nfrom toyctl.node import main\n"
                   "sys.exit(main())\n")
    exe.chmod(0o755)
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setenv("PYTHONPATH", str(site))
    monkeypatch.setenv("PATH", f"{bin_dir}:{Path(sys.executable).parent}:/usr/bin:/bin")
    importlib.invalidate_caches()
    # its share, as colcon or pip lays it out: package.xml and the launch file of its nodes
    share = tmp_path / "prefix" / "share" / "toyctl"
    (share / "launch").mkdir(parents=True)
    (share / "package.xml").write_text("<package format=\"3\"><name>toyctl</name></package>\n")
    (share / "launch" / "toy.launch.yaml").write_text(FRAGMENT)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "prefix"))
    return launch_file()


def test_a_new_controller_runs_in_the_closed_loop_and_is_compared(toy_installed, tmp_path,
                                                                   domain_id, monkeypatch):
    assert "toy" in controllers()
    bag = tmp_path / "paper_1500_toy"
    key = auth.new_key()
    monkeypatch.setenv(auth.KEY_ENV, key)      # as engine-mpc launch makes one
    graph = closed_loop_graph("toy", "paper_1500", START, cycles=CYCLES, bag=str(bag), key=key)
    given = dict(controller="toy", profile="paper_1500", cycles=str(CYCLES), bag=str(bag),
                 speed_rpm=repr(START[0]), fq_mg=repr(START[1]), soi_cad_atdc=repr(START[2]),
                 vgt_pct=repr(START[3]))
    assert [n.spec for n in launch.load(toy_installed, given).nodes] == graph.nodes

    rc = launch.run(launch.from_specs(graph.nodes, "test"), domain_id, grace_s=10.0,
                    out=open(tmp_path / "launch.log", "w"))
    assert rc == 0, (tmp_path / "launch.log").read_text()[-3000:]
    r = BagReader(bag)
    cmds = r.by_cycle("/engine/command")
    assert sorted(cmds) == list(range(1, CYCLES + 1))
    assert {c.source for c in cmds.values()} == {"toy"}      # forwarded, the ECU beside it
    assert sorted(r.by_cycle("/controller/toy/command")) == list(range(1, CYCLES + 1))
    assert sorted(r.by_cycle("/toy/status")) == list(range(1, CYCLES + 1))

    out = subprocess.run([str(Path(sys.executable).parent / "engine-mpc"), "compare", str(bag),
                          "--json", "--no-files"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    row, = json.loads(out.stdout)
    assert row["controller"] == "toy" and row["profile"] == "paper_1500"
    md = subprocess.run([str(Path(sys.executable).parent / "engine-mpc"), "compare", str(bag),
                         "--no-files"], capture_output=True, text=True, timeout=120)
    assert "| Toy P-controller |" in md.stdout
