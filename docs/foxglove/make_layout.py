"""Writes engine-mpc.foxglove.json beside this file: the Foxglove layout of the live view and of
the bags (docs/live.md). Run it after a change here: python3 docs/foxglove/make_layout.py

Every plot is timed by the messages' header stamps (sim time), so the layout reads the same live
(the bridge sends sim time) as on a bag (recorded at wall-clock receive time).
"""
import json
from pathlib import Path

NOX_LIMIT_PPM = 500   # engine_common.limits.NOX_LIMIT_PPM (a test holds the two equal)
CONTROLLERS = ("nmpc", "imitation", "lpv", "ecu")

# Foxglove user script: the NOx limit as a line beside the NOx trace, one point per measurement
LIMIT_SCRIPT = f"""\
// The soft NOx limit of the MPCs (engine_common.limits.NOX_LIMIT_PPM), one point per measurement.
import {{ Input }} from "./types";

export const inputs = ["/engine/measurement"];
export const output = "/studio_script/nox_limit";

type Output = {{ header: {{ stamp: {{ sec: number; nsec: number }}; frame_id: string }}; limit_ppm: number }};

export default function script(event: Input<"/engine/measurement">): Output {{
  return {{ header: event.message.header, limit_ppm: {NOX_LIMIT_PPM} }};
}}
"""


def plot(title, paths):
    return {"foxglovePanelTitle": title,
            "paths": [{"value": v, "enabled": True, "timestampMethod": "headerStamp", "label": label}
                      for label, v in paths],
            "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True,
            "legendDisplay": "floating", "showPlotValuesInLegend": True, "isSynced": True,
            "xAxisVal": "timestamp", "sidebarDimension": 240}


def row(a, b, p=50):
    return {"direction": "row", "splitPercentage": p, "first": a, "second": b}


def col(a, b, p=50):
    return {"direction": "column", "splitPercentage": p, "first": a, "second": b}


def layout():
    m = "/engine/measurement"
    config = {
        # the paper's six panels (its Fig. 9-12): NOx, P_man, torque; FQ, SOI, VGT
        "Plot!nox": plot("NOx [ppm], soft limit 500", [("NOx", f"{m}.nox_ppm"),
                                                       ("limit", "/studio_script/nox_limit.limit_ppm")]),
        "Plot!pman": plot("Intake manifold pressure P_man [Pa]", [("P_man", f"{m}.p_man_pa")]),
        "Plot!torque": plot("Torque [N m]", [("output", f"{m}.torque_nm"),
                                            ("reference", "/reference.torque_ref_nm")]),
        "Plot!fq": plot("Fuel quantity FQ [mg/cycle]", [("applied", f"{m}.fq_mg")]),
        "Plot!soi": plot("Start of injection SOI [CAD aTDC]", [("applied", f"{m}.soi_cad_atdc")]),
        "Plot!vgt": plot("VGT position [%]", [("applied", f"{m}.vgt_pct")]),
        # the controllers: compute time per cycle, and who commands with what status
        "Plot!solve": plot("Controller compute time [ms]",
                           [(c, f"/{c}/status.solve_time_ms") for c in CONTROLLERS]
                           + [("supervisor latency", "/supervisor/status.latency_ms")]),
        "StateTransitions!status": {
            "foxglovePanelTitle": "Command source and controller status (0 ok, 1 warn, 2 error)",
            "paths": [{"value": "/supervisor/status.active", "timestampMethod": "headerStamp"}]
            + [{"value": f"/{c}/status.status", "timestampMethod": "headerStamp"}
               for c in CONTROLLERS],
            "isSynced": True},
        "DiagnosticSummary!diag": {"foxglovePanelTitle": "Diagnostics (live)",
                                   "topicToRender": "/diagnostics", "minLevel": 0, "pinnedIds": [],
                                   "hardwareIdFilter": "", "sortByLevel": True},
        "RawMessages!run": {"foxglovePanelTitle": "Run status", "topicPath": "/engine/run_status",
                            "diffEnabled": False, "diffMethod": "custom", "diffTopicPath": "",
                            "showFullMessageForDiff": False, "expansion": "all"},
    }
    six = col(row(row("Plot!nox", "Plot!pman"), "Plot!torque", 67),
              row(row("Plot!fq", "Plot!soi"), "Plot!vgt", 67), 50)
    side = col(col("Plot!solve", "StateTransitions!status", 50),
               row("DiagnosticSummary!diag", "RawMessages!run", 50), 60)
    config["Tab!main"] = {"activeTabIdx": 0, "tabs": [{"title": "engine-mpc",
                                                        "layout": row(six, side, 70)}]}
    return {"configById": config, "globalVariables": {},
            "userNodes": {"nox-limit": {"name": "NOx limit", "sourceCode": LIMIT_SCRIPT}},
            "playbackConfig": {"speed": 1}, "layout": "Tab!main"}


if __name__ == "__main__":
    out = Path(__file__).with_name("engine-mpc.foxglove.json")
    out.write_text(json.dumps(layout(), indent=2) + "\n")
    print(out)
