"""The middleware's configuration, one definition: `configure()` before every `rclpy.init` of
the project (nodes, tools, monitors), so that each participant loads the project's Fast DDS
profile (fastdds.xml beside this file: short heartbeats, so that a reliable writer repairs a
lost sample within tens of milliseconds; UDP only, without the shared-memory transport, whose
ports a SIGKILLed process leaves to its respawn in a broken state). A user's own
FASTRTPS_DEFAULT_PROFILES_FILE wins."""
from __future__ import annotations

import os
from pathlib import Path

PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
PROFILE = Path(__file__).resolve().parent / "fastdds.xml"


def configure(env: dict | None = None) -> dict:
    """Set the profile in `env` (default: this process's environment, read by Fast DDS when a
    participant is created), unless one is set. Returns `env`."""
    env = os.environ if env is None else env
    if not env.get(PROFILES_ENV):
        env[PROFILES_ENV] = str(PROFILE)
    return env
