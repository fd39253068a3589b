"""Every entry script and `engine-mpc` subcommand answers --help."""
import subprocess
import sys
from pathlib import Path

import pytest

from engine_mpc.cli import commands

COMMANDS = commands()

BIN = Path(sys.executable).parent


@pytest.mark.parametrize("script", ["engine_sim_node", "reference_node", "fixed_command_node",
                                    "command_supervisor", "live_bridge"])
def test_node_help(script):
    out = subprocess.run([str(BIN / script), "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "parameters:" in out.stdout and "usage:" in out.stdout


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_subcommand_help(command):
    out = subprocess.run([str(BIN / "engine-mpc"), command, "--help"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "usage: engine-mpc " + command in out.stdout


def test_unknown_subcommand_is_refused():
    out = subprocess.run([str(BIN / "engine-mpc"), "no-such"], capture_output=True, text=True)
    assert out.returncode == 2 and "unknown command" in out.stderr


@pytest.mark.parametrize("param,needle", [("initial_fq_mg:=200.0", "out of range"),
                                          ("initial_fq_mg:=abc", "expecting type"),
                                          ("mode:=fast", "mode must be")])
def test_bad_plant_parameter_is_refused_with_the_reason(param, needle):
    out = subprocess.run([str(BIN / "engine_sim_node"), "--ros-args", "-p", param],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert needle in out.stdout + out.stderr


@pytest.mark.parametrize("args,needle", [
    ([], "needs a primary controller"),
    (["-p", "primary:=nmpc", "-p", "fallback:=nmpc"], "fallback must differ"),
    (["-p", "primary:=nmpc", "-p", "mode:=fast"], "mode must be lockstep or realtime"),
    (["-p", "primary:=nmpc", "-p", "primary_topics:=['/x']"], "give its type as /x=pkg/msg/Type"),
    (["-p", "primary:=nmpc", "-p", "max_rate:=[1.0, 0.0, 1.0]"], "max_rate must be"),
])
def test_bad_supervisor_configuration_is_refused_with_the_reason(args, needle, domain_id):
    out = subprocess.run([str(BIN / "command_supervisor"), "--ros-args", *args],
                         capture_output=True, text=True, timeout=60,
                         env={**__import__("os").environ, "ROS_DOMAIN_ID": str(domain_id)})
    assert out.returncode == 2 and needle in out.stdout + out.stderr, out.stderr
