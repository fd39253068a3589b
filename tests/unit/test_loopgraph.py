"""One closed-loop graph: the builder (engine_common.loopgraph) and closed_loop.launch.yaml
describe the same nodes for every controller, and the plant waits for roles, not names."""
import pytest

from engine_common import launch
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
    assert {"ecu", "nmpc", "imitation", "fixed"} <= set(controllers())
    assert [n for n, s in controllers().items() if s.in_main_job][:3] == ["ecu", "nmpc", "imitation"]


@pytest.mark.parametrize("controller", sorted(controllers()))
def test_builder_equals_the_launch_file(controller):
    built = closed_loop_graph(controller, "paper_1200", START, cycles=12, bag="bags/x").nodes
    assert from_yaml(launch_file(), controller) == built


def test_options_reach_the_nodes_that_take_them():
    built = closed_loop_graph("nmpc", "paper_1200", START, cycles=12, bag="bags/x",
                              options={"artifact": "/tmp/model"}).nodes
    assert from_yaml(launch_file(), "nmpc", artifact="/tmp/model") == built
    assert {n.name: n.params.get("artifact") for n in built if "artifact" in n.params} == \
        {"state_estimator_node": "/tmp/model", "nmpc_node": "/tmp/model"}
    with pytest.raises(ValueError, match="takes no option"):
        closed_loop_graph("ecu", "paper_1200", START, options={"artifact": "x"})


def test_the_plant_waits_for_the_roles_of_its_graph():
    g = closed_loop_graph("nmpc", "paper_1500", START, monitors=["m1"], bag="b")
    roles = g.node("engine_sim_node").params["expected_roles"]
    assert roles == ["reference", "estimator", "controller", "recorder", "monitor"]
    ready = {"/reference_node": True, "/nmpc_node": True, "/mon": True, "/est": False}
    kinds = {"/reference_node": "reference", "/nmpc_node": "controller", "/mon": "monitor",
             "/est": "estimator"}
    assert missing_roles(roles, ready, kinds) == ["estimator", "recorder"]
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
