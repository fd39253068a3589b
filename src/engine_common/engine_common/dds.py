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
#: how often a participant announces itself under the project's profile (its leaseAnnouncement)
#: and under Fast DDS' own default, in seconds
ANNOUNCE_S, FASTDDS_ANNOUNCE_S = 0.5, 3.0


def configure(env: dict | None = None) -> dict:
    """Set the profile in `env` (default: this process's environment, read by Fast DDS when a
    participant is created), unless one is set. Returns `env`."""
    env = os.environ if env is None else env
    if not env.get(PROFILES_ENV):
        env[PROFILES_ENV] = str(PROFILE)
    return env


def discovery_settle_s(env: dict | None = None) -> float:
    """How long a tool watches the graph stay unchanged before it trusts what it found: two of
    the project's announcement periods and a little (1.2 s) where its profile is the one in
    effect, else one of Fast DDS' default periods and a little (3.2 s; a user's own profile may
    say anything, and the default is the longest of the usual ones). A participant that missed
    the tool's first announcements under load has announced itself again by then."""
    env = os.environ if env is None else env
    given = env.get(PROFILES_ENV, "")
    if given and Path(given).resolve() == PROFILE:
        return 2 * ANNOUNCE_S + 0.2
    return FASTDDS_ANNOUNCE_S + 0.2
