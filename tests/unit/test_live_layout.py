"""The committed Foxglove layout (docs/foxglove/): what it plots exists in our messages and in
our bags, so a renamed field or topic cannot leave a panel silently empty."""
import importlib.util
import json
import re
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray

from engine_common import limits, topics
from engine_common.loopgraph import FALLBACK, controller, controllers, recorded_topics
from engine_interfaces.msg import (ControllerStatus, EngineMeasurement, RunStatus,
                                   SupervisorStatus, TorqueReference)

DOCS = Path(__file__).resolve().parents[2] / "docs" / "foxglove"
LAYOUT = DOCS / "engine-mpc.foxglove.json"
SCRIPT_PREFIX = "/studio_script/"


def generator():
    spec = importlib.util.spec_from_file_location("make_layout", DOCS / "make_layout.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def message_type(topic: str):
    fixed = {topics.MEASUREMENT: EngineMeasurement, topics.REFERENCE: TorqueReference,
             topics.RUN_STATUS: RunStatus, topics.SUPERVISOR_STATUS: SupervisorStatus,
             topics.DIAGNOSTICS: DiagnosticArray}
    if topic in fixed:
        return fixed[topic]
    if any(topic == topics.controller_status(c) for c in controllers()):
        return ControllerStatus
    raise AssertionError(f"the layout plots a topic no node publishes: {topic}")


def paths(layout):
    for panel, cfg in layout["configById"].items():
        for p in cfg.get("paths", []):
            yield panel, p["value"]
        if "topicPath" in cfg:
            yield panel, cfg["topicPath"]
        if "topicToRender" in cfg:
            yield panel, cfg["topicToRender"]


def test_the_committed_layout_is_the_generators():
    assert json.loads(LAYOUT.read_text()) == generator().layout()


def test_every_plotted_field_exists_in_its_message():
    layout = json.loads(LAYOUT.read_text())
    seen = set()
    for panel, value in paths(layout):
        if value.startswith(SCRIPT_PREFIX):
            continue
        topic, _, field = value.partition(".")
        cls = message_type(topic)
        seen.add(topic)
        if field:
            assert field in cls.get_fields_and_field_types(), (panel, value)
        if panel.startswith("Plot!"):
            assert layout["configById"][panel]["paths"][0]["timestampMethod"] == "headerStamp"
    assert {topics.MEASUREMENT, topics.REFERENCE, topics.SUPERVISOR_STATUS} <= seen


def test_what_it_plots_is_in_every_closed_loop_bag_but_the_live_diagnostics():
    layout = json.loads(LAYOUT.read_text())
    shown = {v.partition(".")[0] for _, v in paths(layout) if not v.startswith(SCRIPT_PREFIX)}
    recorded = set()
    for name in controllers():
        spec = controller(name)
        fb = controller(FALLBACK) if name != FALLBACK else None
        recorded |= set(recorded_topics(spec, fb))
    assert shown - recorded == {topics.DIAGNOSTICS}


def test_the_limit_line_is_the_mpcs_soft_limit():
    layout = json.loads(LAYOUT.read_text())
    (script,) = layout["userNodes"].values()
    src = script["sourceCode"]
    assert re.search(r"limit_ppm: (\d+)", src).group(1) == f"{limits.NOX_LIMIT_PPM:.0f}"
    assert 'inputs = ["/engine/measurement"]' in src
    assert 'output = "/studio_script/nox_limit"' in src


def test_every_panel_is_placed_once():
    layout = json.loads(LAYOUT.read_text())
    placed = []

    def walk(node):
        if isinstance(node, str):
            placed.append(node)
        else:
            walk(node["first"])
            walk(node["second"])
    for tab in layout["configById"][layout["layout"]]["tabs"]:
        walk(tab["layout"])
    assert sorted(placed) == sorted(k for k in layout["configById"] if not k.startswith("Tab!"))
