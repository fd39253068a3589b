"""The middleware's configuration, one definition: `init()` (or `configure()` before
`rclpy.init`) in every process of the project (nodes, tools, monitors), so that each participant
loads the project's Fast DDS profile (fastdds.xml beside this file: short heartbeats, so that a
reliable writer repairs a lost sample within tens of milliseconds; UDP only, without the
shared-memory transport, whose ports a SIGKILLed process leaves to its respawn in a broken state
and a stopped one holds locked). A user's own FASTRTPS_DEFAULT_PROFILES_FILE wins.

ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (every graph the tools start, every test): rmw_fastrtps
(Jazzy) then appends a shared-memory transport and a UDP transport of its own to the profile's,
whatever the profile says. So under that range the participant loads fastdds_localhost.xml
instead, which configures the same localhost-only discovery itself (no multicast, unicast
announcements to the ports of 127.0.0.1) over UDP alone, and `init` hands rclpy the range as
SUBNET, for which rmw_fastrtps leaves the profile as it is (BENCHMARKS.md, "A stalled peer's
shared-memory port")."""
from __future__ import annotations

import os
from pathlib import Path

PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
PROFILE = Path(__file__).resolve().parent / "fastdds.xml"
#: the same profile for ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, discovery on localhost included
LOCALHOST_PROFILE = PROFILE.with_name("fastdds_localhost.xml")
RANGE_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"
#: how often a participant announces itself under the project's profile (its leaseAnnouncement)
#: and under Fast DDS' own default, in seconds
ANNOUNCE_S, FASTDDS_ANNOUNCE_S = 0.5, 3.0


def _ours(path: str) -> bool:
    return bool(path) and Path(path).resolve() in (PROFILE, LOCALHOST_PROFILE)


def _localhost(env) -> bool:
    return env.get(RANGE_ENV, "").strip().upper() == "LOCALHOST"


def configure(env: dict | None = None) -> dict:
    """Set the project's profile in `env` (default: this process's environment, read by Fast
    DDS when the process's first participant is created) for the discovery range `env` asks
    for, unless the user set a profile of their own. Returns `env`."""
    env = os.environ if env is None else env
    given = env.get(PROFILES_ENV, "")
    if not given or _ours(given):
        env[PROFILES_ENV] = str(LOCALHOST_PROFILE if _localhost(env) else PROFILE)
    return env


def init(**kwargs) -> None:
    """`rclpy.init(**kwargs)` under the project's profile (configure). Where the profile is the
    localhost one, rclpy is handed the range as SUBNET for the call (rcl reads it there), so that
    rmw_fastrtps adds no transport to the profile's; the environment is left as it was."""
    import rclpy   # configure() and discovery_settle_s serve tools that load no middleware
    configure()
    if not (_localhost(os.environ) and _ours(os.environ.get(PROFILES_ENV, ""))):
        rclpy.init(**kwargs)
        return
    asked = os.environ[RANGE_ENV]
    os.environ[RANGE_ENV] = "SUBNET"
    try:
        rclpy.init(**kwargs)
    finally:
        os.environ[RANGE_ENV] = asked


def discovery_settle_s(env: dict | None = None) -> float:
    """How long a tool watches the graph stay unchanged before it trusts what it found: two of
    the project's announcement periods and a little (1.2 s) where its profile is the one in
    effect, else one of Fast DDS' default periods and a little (3.2 s; a user's own profile may
    say anything, and the default is the longest of the usual ones). A participant that missed
    the tool's first announcements under load has announced itself again by then."""
    env = os.environ if env is None else env
    if _ours(env.get(PROFILES_ENV, "")):
        return 2 * ANNOUNCE_S + 0.2
    return FASTDDS_ANNOUNCE_S + 0.2
