"""One closed-loop graph: the builder (engine_common.loopgraph) and closed_loop.launch.yaml
describe the same nodes for every controller, and the plant waits for roles, not names."""
import pytest

from engine_common import auth
from ros_tools import launch
from engine_common.lockstep import missing_roles
from engine_common.loopgraph import closed_loop_graph, controllers
from engine_mpc.runner import launch_file

START = (1200.0, 41.5, 3.25, 90.0)


def from_yaml(path, controller, **given):
    args = dict(controller=controller, profile="paper_1200", cycles="12", bag="bags/x",
                speed_rpm=repr(START[0]), fq_mg=repr(START[1]), soi_cad_atdc=repr(START[2]),
                vgt_pct=repr(START[3]), **given)
    return [n.spec for n in launch.load(path, args).nodes]


def test_every_builtin_controller_is_registered():
    assert {"ecu", "lpv", "nmpc", "nmpc_speed", "imitation", "imitation_speed",
            "fixed"} <= set(controllers())
    # the main job's rows: the two baselines, the default NMPC, the paper's, the default's clone
    assert [n for n, s in controllers().items() if s.in_main_job][:5] == [
        "ecu", "lpv", "nmpc_speed", "nmpc", "imitation_speed"]


@pytest.fixture
def key(monkeypatch):
    k = auth.new_key()
    monkeypatch.setenv(auth.KEY_ENV, k)    # the file passes $(env ENGINE_MPC_COMMAND_KEY) on
    return k


@pytest.mark.parametrize("controller", sorted(controllers()))
def test_builder_equals_the_launch_file(controller, key):
    built = closed_loop_graph(controller, "paper_1200", START, cycles=12, bag="bags/x",
                              key=key).nodes
    assert from_yaml(launch_file(), controller) == built
    rt = closed_loop_graph(controller, "paper_1200", START, cycles=12, bag="bags/x", key=key,
                           plant=dict(mode="realtime", real_time_factor=0.5), respawn=True).nodes
    assert from_yaml(launch_file(), controller, mode="realtime", real_time_factor="0.5",
                     respawn="true") == rt


def test_live_adds_the_bridge_and_nothing_waits_for_it(key):
    built = closed_loop_graph("nmpc", "paper_1200", START, cycles=12, bag="bags/x", key=key,
                              live=dict(host="127.0.0.1", port=9001)).nodes
    assert from_yaml(launch_file(), "nmpc", live="true", live_port="9001") == built
    plain = closed_loop_graph("nmpc", "paper_1200", START, cycles=12, bag="bags/x", key=key).nodes
    assert [n.name for n in built] == [n.name for n in plain] + ["live_bridge"]
    # the plant waits for the same roles with the bridge as without it
    assert built[0].params["expected_roles"] == plain[0].params["expected_roles"]


def test_the_ecu_is_the_live_fallback_and_only_plant_and_supervisor_hold_the_key(key):
    g = closed_loop_graph("imitation", "paper_1500", START, bag="b", key=key)
    names = [n.name for n in g.nodes]
    assert names == ["engine_sim_node", "reference_node", "imitation_node", "benchmark_ecu_node",
                     "command_supervisor", "bag_recorder"]
    assert {n.name for n in g.nodes if n.env} == {"engine_sim_node", "command_supervisor"}
    assert g.node("engine_sim_node").env == {auth.KEY_ENV: key}
    sup = g.node("command_supervisor").params
    assert (sup["primary"], sup["fallback"]) == ("imitation", "ecu")
    assert "/controller/imitation/command" in g.node("bag_recorder").params["topics"]
    # the ECU as primary has no second ECU beside it; unsupervised graphs hold no key
    ecu = closed_loop_graph("ecu", "paper_1500", START)
    assert [n.name for n in ecu.nodes].count("benchmark_ecu_node") == 1
    assert ecu.node("command_supervisor").params["fallback"] == ""
    demo = closed_loop_graph("fixed", "paper_1500", START, supervised=False)
    assert not any(n.env for n in demo.nodes)
    assert "command_supervisor" not in [n.name for n in demo.nodes]
    assert demo.node("fixed_command_node").remaps == {}
    # two graphs, two keys
    assert closed_loop_graph("ecu", "p", START).node("engine_sim_node").env != \
        closed_loop_graph("ecu", "p", START).node("engine_sim_node").env


def test_options_reach_the_nodes_that_take_them(key):
    built = closed_loop_graph("nmpc", "paper_1200", START, cycles=12, bag="bags/x", key=key,
                              options={"artifact": "/tmp/model"}).nodes
    assert from_yaml(launch_file(), "nmpc", artifact="/tmp/model") == built
    assert {n.name: n.params.get("artifact") for n in built if "artifact" in n.params} == \
        {"state_estimator_node": "/tmp/model", "nmpc_node": "/tmp/model"}
    with pytest.raises(ValueError, match="takes no option"):
        closed_loop_graph("ecu", "paper_1200", START, options={"artifact": "x"})
    # the speed-aware NMPC: its own option, passed as `artifact`, the committed model if empty
    for given, want in (({}, "speed_aware"), ({"speed_artifact": "/tmp/s"}, "/tmp/s")):
        built = closed_loop_graph("nmpc_speed", "paper_1200", START, cycles=12, bag="bags/x",
                                  key=key, options=given).nodes
        assert from_yaml(launch_file(), "nmpc_speed", **given) == built
        assert {n.name: (n.executable, n.params.get("artifact")) for n in built
                if "artifact" in n.params} == {"state_estimator_node": ("state_estimator_node", want),
                                               "nmpc_node": ("nmpc_speed_node", want)}


def test_the_plant_waits_for_the_roles_of_its_graph():
    g = closed_loop_graph("nmpc", "paper_1500", START, monitors=["m1"], bag="b")
    roles = g.node("engine_sim_node").params["expected_roles"]
    assert roles == ["reference", "estimator", "controller", "controller", "supervisor",
                     "recorder", "monitor"]
    ready = {"/reference_node": True, "/nmpc_node": True, "/mon": True, "/est": False,
             "/command_supervisor": True}
    kinds = {"/reference_node": "reference", "/nmpc_node": "controller", "/mon": "monitor",
             "/est": "estimator", "/command_supervisor": "supervisor"}
    # the ECU beside the NMPC is a second controller
    assert missing_roles(roles, ready, kinds) == ["estimator", "controller", "recorder"]
    assert missing_roles(["monitor", "monitor"], ready, kinds) == ["monitor"]


def test_unknown_controller_is_refused_with_the_known_ones():
    with pytest.raises(KeyError, match="unknown controller 'mpc'.*ecu"):
        closed_loop_graph("mpc", "paper_1500", START)


def test_a_broken_controller_plugin_hides_no_other_and_is_named(tmp_path, monkeypatch):
    info = tmp_path / "brokenctl-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: brokenctl\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[engine-mpc.controllers]\nbroken = no_such_pkg.spec:X\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert {"ecu", "nmpc", "imitation"} <= set(controllers())
    with pytest.raises(KeyError, match="broken.*failed to load.*no_such_pkg"):
        closed_loop_graph("broken", "paper_1500", START)
