"""The ECU node's entry script and the calibration command answer --help."""
import subprocess
import sys
from pathlib import Path

BIN = Path(sys.executable).parent


def test_node_help_lists_its_parameters():
    out = subprocess.run([str(BIN / "benchmark_ecu_node"), "--help"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "usage: benchmark_ecu_node" in out.stdout and "parameters:" in out.stdout
    for name in ("maps_file", "intake_temperature_correction", "ambient_pressure_correction"):
        assert name in out.stdout


def test_calibrate_help():
    out = subprocess.run([str(BIN / "engine-mpc"), "calibrate-ecu", "--help"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "usage: engine-mpc calibrate-ecu" in out.stdout and "--coarse" in out.stdout
