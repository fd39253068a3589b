"""`engine-mpc replay` as a regression tool: the committed controllers re-run on the committed
reference bags answer every cycle exactly as recorded (exit 0); a changed setting is caught and
located (exit 1); bad input is refused with one line (exit 2)."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from engine_common import topics
from engine_common.bag import BagReader
from engine_common.procgraph import isolated_env

from bags import ECU, NMPC, REF, cut

BIN = Path(sys.executable).parent
DATA = Path(__file__).resolve().parents[1] / "fixtures"


def replay(domain, *args, timeout=300):
    return subprocess.run([str(BIN / "engine-mpc"), "replay", *map(str, args)],
                          env=isolated_env(domain), capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("bag,controller", [("paper_1500_nmpc", "nmpc"),
                                            ("paper_1200_imitation_speed", "imitation_speed"),
                                            ("paper_1500_ecu", "ecu"),
                                            # the speed-aware NMPC: references with the speed
                                            # preview (TorqueReference version 2)
                                            ("paper_1200_nmpc_speed", "nmpc_speed")])
def test_an_unchanged_controller_replays_its_reference_bag_exactly(bag, controller, tmp_path,
                                                                   domain_id):
    """Every cycle, to the last bit (--tol 0), on any x86-64 machine: portable numerics
    (docs/design.md, "Numerics"; other machines emulated: test_numerics_emulation.py)."""
    out = tmp_path / "out"
    res = replay(domain_id, REF / bag, "--controller", controller, "--out", out, "--tol", 0)
    report = json.loads((out / "report.json").read_text())
    assert report["cycles"] == 1476 and report["tol"] == 0
    assert res.returncode == 0, res.stdout + res.stderr
    assert report["ok"] and all(a["max_abs"] == 0.0 for a in report["actuators"])
    assert "every command matches" in res.stdout
    # both bags carry their numerics fingerprint: the same scheme and math
    rec, now = report["numerics"]["recorded"], report["numerics"]["now"]
    assert rec["scheme"] == now["scheme"] == "1" and rec["pmath"] and now["sources"]
    # the replayed bag holds the controller's own answers and statuses, every cycle
    r = BagReader(out / "bag")
    assert sorted(r.by_cycle(topics.controller_command(controller))) == list(range(1, 1477))
    assert len(r.by_cycle(topics.controller_status(controller))) == 1476


def test_a_bag_recorded_before_portable_numerics_still_replays_and_says_why_bits_differ(
        tmp_path, domain_id):
    """The first 60 cycles of the NMPC's reference bag as it was before portable numerics (no
    fingerprint; numpy's and glibc's kernels of an AMD EPYC): within the default tolerance every
    command matches; to the last bit not, and the report says why."""
    bag = DATA / "paper_1500_nmpc_before_portable"
    res = replay(domain_id, bag, "--controller", "nmpc", "--out", tmp_path / "a")
    assert res.returncode == 0, res.stdout + res.stderr
    res = replay(domain_id, bag, "--controller", "nmpc", "--out", tmp_path / "b", "--tol", 0)
    assert res.returncode == 1, res.stdout + res.stderr
    report = json.loads((tmp_path / "b" / "report.json").read_text())
    assert report["numerics"]["recorded"] == {} and report["numerics"]["now"]["scheme"] == "1"
    assert any("predates portable numerics" in n for n in report["notes"]), report["notes"]
    assert "predates portable numerics" in res.stdout


def test_a_changed_setting_is_caught_and_located(tmp_path, domain_id):
    out = tmp_path / "out"
    res = replay(domain_id, NMPC, "--controller", "nmpc", "--set", "nmpc_node.w_nox=0.4",
                 "--cycles", "120", "--out", out)
    assert res.returncode == 1, res.stdout + res.stderr
    report = json.loads((out / "report.json").read_text())
    assert not report["ok"] and report["cycles"] == 120
    assert report["changes"] == {"nmpc_node.w_nox": 0.4}
    first = report["first_differing"]
    assert isinstance(first, int) and 1 <= first <= 120
    assert f"the first at cycle {first}" in res.stdout
    worst = {a["label"]: a["max_abs"] for a in report["actuators"]}
    assert max(worst.values()) > 1e-3            # a real change of behaviour, not rounding
    md = (out / "report.md").read_text()
    assert "`nmpc_node.w_nox=0.4`" in md and "| FQ [mg] |" in md
    assert (out / "commands.png").stat().st_size > 10_000


def _one_line_error(res, started=False):
    """Exit 2, no traceback, one error line (after the progress line when the graph started)."""
    assert res.returncode == 2, res.stdout + res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 + started and lines[-1].startswith("engine-mpc replay: error: "), \
        res.stderr
    assert "Traceback" not in res.stderr
    return lines[-1]


def test_bad_input_gives_one_line_and_exit_2(tmp_path, domain_id):
    noref = cut(ECU, tmp_path / "noref", drop_topics=(topics.REFERENCE,), cycles=20)
    assert "has no /reference" in _one_line_error(replay(domain_id, noref, "--controller", "ecu"))
    line = _one_line_error(replay(domain_id, ECU, "--controller", "nmpc"))
    assert "holds no command of controller 'nmpc'" in line and "--controller ecu" in line
    broken = cut(ECU, tmp_path / "broken", cycles=300)
    mcap = next(broken.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 3])
    assert "was cut off" in _one_line_error(replay(domain_id, broken, "--controller", "ecu"))
    assert "unknown controller 'mpc'" in _one_line_error(replay(domain_id, ECU, "--controller",
                                                                "mpc"))
    assert "has no parameter 'wnox'" in _one_line_error(
        replay(domain_id, NMPC, "--controller", "nmpc", "--set", "nmpc_node.wnox=1.0"))
    # a bad artifact option is refused before any graph starts (the controller's check loads it)
    line = _one_line_error(replay(domain_id, ECU, "--controller", "ecu", "--maps-file",
                                  tmp_path / "none.yaml", "--out", tmp_path / "o"))
    assert "cannot run 'ecu'" in line and "none.yaml" in line
    # a value only the node sees: the graph starts, the node says why, the replay stops at once
    line = _one_line_error(replay(domain_id, ECU, "--controller", "ecu", "--set",
                                  f"benchmark_ecu_node.maps_file={tmp_path / 'none.yaml'}",
                                  "--out", tmp_path / "o"), started=True)
    assert "benchmark_ecu_node: maps refused: " in line and "none.yaml" in line
