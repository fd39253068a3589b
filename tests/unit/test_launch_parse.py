"""Launch YAML files: the ros2 launch subset, substitutions, conditions, overrides, and refusals
that name the line and the reason."""
import subprocess
import sys
from pathlib import Path

import pytest

from ros_tools.launch import LaunchError, apply_overrides, load

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "ros_ws" / "launch" / "plant_demo.launch.yaml"
BIN = Path(sys.executable).parent


def write(tmp_path, text, name="g.launch.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_plant_demo_graph():
    desc = load(DEMO, {"cycles": "50", "bag": "/tmp/x"})
    nodes = {n.spec.name: n for n in desc.nodes}
    assert list(nodes) == ["engine_sim_node", "reference_node", "fixed_command_node", "bag_recorder"]
    plant = nodes["engine_sim_node"]
    assert plant.shutdown_on_exit and plant.package == "engine_sim_node"
    assert plant.spec.params["expected_roles"] == ["reference", "controller", "recorder"]
    assert plant.spec.params["initial_fq_mg"] == 46.0
    assert plant.spec.params_files == [str((ROOT / "ros_ws/config/engine_sim_node.yaml").resolve())] \
        or Path(plant.spec.params_files[0]).resolve() == (ROOT / "ros_ws/config/engine_sim_node.yaml").resolve()
    assert nodes["reference_node"].spec.params == {"profile": "paper_1500", "cycles": 50}
    rec = nodes["bag_recorder"].spec
    assert rec.executable == "bag_recorder" and rec.params["output"] == "/tmp/x"
    assert "/engine/measurement" in rec.params["topics"]
    without = load(DEMO, {"record": "false"})
    assert [n.spec.name for n in without.nodes] == ["engine_sim_node", "reference_node",
                                                    "fixed_command_node"]
    assert without.nodes[0].spec.params["expected_roles"] == ["reference", "controller"]


def test_substitutions_conditions_remaps(tmp_path, monkeypatch):
    monkeypatch.setenv("ENGINE_TEST_PROFILE", "paper_1200")
    p = write(tmp_path, """
launch:
- arg: {name: controller, default: fixed}
- arg: {name: ns, default: ""}
- let: {name: prof, value: $(env ENGINE_TEST_PROFILE)}
- node:
    pkg: engine_sim_node
    exec: reference_node
    param:
    - {name: profile, value: $(var prof)}
    - {name: preview, value: 3}
    - {name: label, value: "'$(var controller)'"}
    remap:
    - {from: /reference, to: /x/reference}
- node:
    pkg: engine_sim_node
    exec: fixed_command_node
    name: ctl_fixed
    if: $(eval "'$(var controller)' == 'fixed'")
- node:
    pkg: engine_sim_node
    exec: fixed_command_node
    name: ctl_other
    unless: $(eval "'$(var controller)' == 'fixed'")
    param:
    - {name: fq_mg, value: $(env NOT_SET_ANYWHERE 42.5)}
""")
    desc = load(p)
    assert [n.spec.name for n in desc.nodes] == ["reference_node", "ctl_fixed"]
    ref = desc.nodes[0].spec
    assert ref.params == {"profile": "paper_1200", "preview": 3, "label": "fixed"}
    assert ref.remaps == {"/reference": "/x/reference"}
    other = load(p, {"controller": "nmpc"})
    assert [n.spec.name for n in other.nodes] == ["reference_node", "ctl_other"]
    assert other.nodes[1].spec.params["fq_mg"] == 42.5
    apply_overrides(other, ["ctl_other.fq_mg=50.0", "reference_node.profile=random"])
    assert other.nodes[1].spec.params["fq_mg"] == 50.0
    assert other.nodes[0].spec.params["profile"] == "random"
    with pytest.raises(LaunchError, match="no node 'ghost'"):
        apply_overrides(other, ["ghost.x=1"])


@pytest.mark.parametrize("text,line,reason", [
    ("launch:\n- node: {pkg: a, exec: b\n", 3, "not valid YAML"),
    ("launch:\n- arg: {name: a, default: x}\n- nod: {pkg: a}\n", 3, "unknown action 'nod'"),
    ("launch:\n- node:\n    pkg: a\n    exec: b\n    colour: red\n", 5, "unknown node attribute 'colour'"),
    ("launch:\n- node:\n    pkg: a\n", 3, "node needs 'exec'"),
    ("launch:\n- node:\n    pkg: a\n    exec: b\n    param:\n    - {name: x}\n", 6, "{name: N, value: V}"),
    ("launch:\n- node:\n    pkg: a\n    exec: $(var nope)\n", 4, "undefined launch argument 'nope'"),
    ("launch:\n- node:\n    pkg: a\n    exec: b\n    if: maybe\n", 5, "must be true/false"),
    ("launch:\n- node:\n    pkg: a\n    exec: b\n    param:\n    - {from: /no/such.yaml}\n", 6, "does not exist"),
    ("launch:\n- node: {pkg: a, exec: b}\n- node: {pkg: a, exec: b}\n", 3, "two nodes named 'b'"),
    ("nodes: []\n", 1, "one key, 'launch:'"),
    ("launch:\n- arg: {name: needed}\n", 2, "has no default"),
    ("launch:\n- arg: {name: c, default: mpc, choice: [{value: ecu}, {value: nmpc}]}\n", 2,
     "launch argument 'c': 'mpc' is not valid; valid options are: ecu, nmpc"),
    ("launch:\n- arg: {name: c, default: a, choice: a}\n", 2, "choice must be a list"),
])
def test_malformed_files_are_refused_with_line_and_reason(tmp_path, text, line, reason):
    p = write(tmp_path, text)
    with pytest.raises(LaunchError) as exc:
        load(p)
    assert f"{p}:{line}:" in str(exc.value) and reason in str(exc.value), str(exc.value)


def test_cli_refuses_without_a_traceback(tmp_path):
    bad = write(tmp_path, "launch:\n- node:\n    pkg: a\n    exec: b\n    colour: red\n")
    for args in ([str(bad)], [str(tmp_path / "missing.yaml")], [str(DEMO), "nope:=1"],
                 [str(DEMO), "--set", "broken"], [str(DEMO), "cycles=3"]):
        out = subprocess.run([str(BIN / "engine-mpc"), "launch", *args], capture_output=True,
                             text=True, timeout=60)
        assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
        assert "error:" in out.stderr
    out = subprocess.run([str(BIN / "engine-mpc"), "launch", str(bad)], capture_output=True, text=True)
    assert f"{bad}:5: unknown node attribute 'colour'" in out.stderr


def test_unknown_executable_fails_naming_the_node(tmp_path):
    p = write(tmp_path, "launch:\n- node: {pkg: ghost_pkg, exec: ghost_exec, name: ghost}\n")
    out = subprocess.run([str(BIN / "engine-mpc"), "launch", str(p)], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 1 and "node 'ghost' failed to start" in out.stderr
    assert "ghost_exec" in out.stderr and "Traceback" not in out.stderr


def test_respawn_delay_and_env_are_parsed_and_refused_when_bad(tmp_path):
    p = write(tmp_path, """launch:
- node:
    pkg: a
    exec: b
    respawn: "true"
    respawn_delay: "0.5"
    env:
    - {name: ENGINE_MPC_COMMAND_KEY, value: $(env ENGINE_MPC_COMMAND_KEY abc)}
""")
    spec = load(p).nodes[0].spec
    assert spec.respawn and spec.respawn_delay == 0.5
    assert spec.env == {"ENGINE_MPC_COMMAND_KEY": "abc"}
    bad = write(tmp_path, "launch:\n- node:\n    pkg: a\n    exec: b\n    respawn_delay: soon\n",
                "bad.launch.yaml")
    with pytest.raises(LaunchError, match=":5: respawn_delay must be seconds"):
        load(bad)


def test_a_dying_node_is_respawned_or_reported_and_only_shutdown_nodes_end_the_launch(
        tmp_path, monkeypatch, domain_id):
    """As `ros2 launch`: the plant (on_exit: shutdown) ends the launch; a respawned node comes
    back; another node's death is reported and makes the exit code non-zero at the end; the
    command key reaches only the nodes whose `env` passes it."""
    bindir = tmp_path / "bin"
    bindir.mkdir()
    scripts = {
        "plantish": "sleep 4; exit 0",
        # the key comes in an inherited pipe, never in the environment
        "flaky": 'echo "start env=${ENGINE_MPC_COMMAND_KEY:-none} '
                 'fd=$(cat /dev/fd/$ENGINE_MPC_COMMAND_KEY_FD)"'
                 f' >> {tmp_path}/flaky.log; sleep 0.5; exit 3',
        "mortal": 'echo "env=${ENGINE_MPC_COMMAND_KEY:-none} fd=${ENGINE_MPC_COMMAND_KEY_FD:-none}"'
                  f' > {tmp_path}/mortal.log; sleep 0.5; kill -9 $$',
    }
    for name, body in scripts.items():
        f = bindir / name
        f.write_text(f"#!/bin/sh\n{body}\n")
        f.chmod(0o755)
    monkeypatch.setenv("PATH", f"{bindir}:{__import__('os').environ['PATH']}")
    p = write(tmp_path, """launch:
- node: {pkg: x, exec: plantish, on_exit: shutdown}
- node:
    pkg: x
    exec: flaky
    respawn: "true"
    respawn_delay: "0.3"
    env:
    - {name: ENGINE_MPC_COMMAND_KEY, value: $(env ENGINE_MPC_COMMAND_KEY)}
- node: {pkg: x, exec: mortal}
""")
    out = subprocess.run([str(BIN / "engine-mpc"), "launch", str(p), "--domain-id", str(domain_id)],
                         capture_output=True, text=True, timeout=60,
                         env={**__import__("os").environ, "ENGINE_MPC_COMMAND_KEY": "k" * 64})
    assert "[launch] node 'mortal' died: killed by SIGKILL" in out.stdout
    assert "node 'flaky' respawned (restart 2)" in out.stdout
    assert "[launch] node 'plantish' finished" in out.stdout     # the launch went on to the end
    assert out.returncode == 1 and "node 'mortal' died" in out.stderr
    assert "node 'flaky' died" not in out.stderr                # respawned as asked
    starts = [s for s in (tmp_path / "flaky.log").read_text().split("\n") if s]
    assert len(starts) >= 3 and set(starts) == {"start env=none fd=" + "k" * 64}  # each respawn
    assert (tmp_path / "mortal.log").read_text().strip() == "env=none fd=none"


def test_only_and_without_pick_the_part_of_a_graph_one_machine_runs(monkeypatch):
    from ros_tools.launch import select_nodes
    monkeypatch.setenv("ENGINE_MPC_COMMAND_KEY", "ab" * 32)
    loop = ROOT / "ros_ws" / "launch" / "closed_loop.launch.yaml"
    controller_host = load(loop, {"controller": "nmpc"})
    select_nodes(controller_host, ["state_estimator_node", "nmpc_node"], [])
    assert [n.spec.name for n in controller_host.nodes] == ["state_estimator_node", "nmpc_node"]
    plant_host = load(loop, {"controller": "nmpc"})
    select_nodes(plant_host, [], ["state_estimator_node", "nmpc_node"])
    names = [n.spec.name for n in plant_host.nodes]
    assert "nmpc_node" not in names and names[0] == "engine_sim_node" and \
        "command_supervisor" in names and "benchmark_ecu_node" in names
    # the plant still waits for the controller host's nodes to announce themselves
    assert plant_host.nodes[0].spec.params["expected_roles"].count("estimator") == 1
    with pytest.raises(LaunchError, match="no node\\(s\\) ghost"):
        select_nodes(load(loop, {"controller": "nmpc"}), ["ghost"], [])


CHILD = """launch:
- arg: {name: who, default: child-default}
- arg: {name: size, default: "1"}
- arg: {name: as, default: inner}
- node: {pkg: p, exec: inner, name: $(var as), param: [{name: who, value: $(var who)}, {name: size, value: $(var size)}]}
"""


def test_an_include_sees_the_parents_configurations_and_its_own_args_alone(tmp_path):
    """As ros2 launch: the included file sees what the including file set; the include's own
    args win there, and only there; its arg defaults apply where nothing set the name."""
    write(tmp_path, CHILD, "child.launch.yaml")
    parent = write(tmp_path, """launch:
- arg: {name: who, default: parent}
- include: {file: "$(dirname)/child.launch.yaml"}
- include:
    file: child.launch.yaml
    arg: [{name: size, value: "7"}, {name: as, value: second}]
- node: {pkg: p, exec: outer, name: outer, param: [{name: who, value: $(var who)}]}
""")
    desc = load(parent, {})
    got = [(n.spec.executable, n.spec.params) for n in desc.nodes]
    assert got[0] == ("inner", {"who": "parent", "size": 1})
    assert got[1] == ("inner", {"who": "parent", "size": 7})
    assert got[2] == ("outer", {"who": "parent"})
    # the command line reaches the included file too, and an arg only it declares is known
    desc = load(parent, {"who": "cli", "size": "3"})
    assert [n.spec.params.get("size") for n in desc.nodes] == [3, 7, None]
    assert desc.nodes[0].spec.params["who"] == "cli"


def test_an_include_with_a_false_condition_is_not_read_and_a_missing_one_is_named(tmp_path):
    p = write(tmp_path, """launch:
- include: {file: /nowhere/x.launch.yaml, if: "false"}
- include: {file: /nowhere/y.launch.yaml, unless: "true"}
""")
    assert load(p, {}).nodes == []
    bad = write(tmp_path, "launch:\n- include: {file: /nowhere/z.launch.yaml}\n", "bad.launch.yaml")
    with pytest.raises(LaunchError, match=r"bad.launch.yaml:2: cannot read the included file "
                                          r"'/nowhere/z.launch.yaml'"):
        load(bad, {})
    loop = write(tmp_path, "launch:\n- include: {file: self.launch.yaml}\n", "self.launch.yaml")
    with pytest.raises(LaunchError, match="nested deeper than"):
        load(loop, {})
    with pytest.raises(LaunchError, match="unknown launch argument"):
        load(p, {"nobody_declares": "1"})


def test_eval_takes_modules_as_ros2_launch_does(tmp_path):
    p = write(tmp_path, """launch:
- node:
    pkg: p
    exec: e
    param:
    - {name: floor, value: "$(eval \\"floor(2.5)\\")"}
    - {name: mod, value: "$(eval \\"json.dumps([1, 2])\\" json)"}
    - {name: two, value: "$(eval \\"importlib.import_module('math').pi > 3 and os.sep\\" importlib,os)"}
""")
    params = load(p, {}).nodes[0].spec.params
    assert params == {"floor": 2, "mod": [1, 2], "two": "/"}
    bad = write(tmp_path, """launch:\n- node: {pkg: p, exec: e, param: [{name: x, value: "$(eval \\"json.dumps(1)\\")"}]}\n""",
                "bad.launch.yaml")
    with pytest.raises(LaunchError, match="cannot evaluate"):      # json was not given
        load(bad, {})


def test_the_closed_loop_file_names_an_unknown_controller_with_the_known_ones(monkeypatch):
    monkeypatch.setenv("ENGINE_MPC_COMMAND_KEY", "ab" * 32)
    loop = ROOT / "ros_ws" / "launch" / "closed_loop.launch.yaml"
    with pytest.raises(LaunchError, match=r"unknown controller 'nope' \(known: ecu, lpv"):
        load(loop, {"controller": "nope"})
