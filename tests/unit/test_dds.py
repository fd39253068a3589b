"""The project's Fast DDS profile (engine_common.dds): set unless the user set one, and accepted
by the middleware."""
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from engine_common import dds


def test_the_profile_is_set_unless_the_user_set_one():
    env = dds.configure({})
    assert env[dds.PROFILES_ENV] == str(dds.PROFILE) and dds.PROFILE.exists()
    mine = {dds.PROFILES_ENV: "/etc/my_fastdds.xml"}
    assert dds.configure(mine)[dds.PROFILES_ENV] == "/etc/my_fastdds.xml"


def test_fast_dds_loads_the_profile_without_complaint(domain_id):
    ns = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    root = ET.parse(dds.PROFILE).getroot()
    hb = root.find("p:data_writer/p:times/p:heartbeatPeriod", ns)
    assert int(hb.find("p:sec", ns).text) == 0 and int(hb.find("p:nanosec", ns).text) <= 10**8
    # UDP only: a SIGKILLed process's shared-memory port is not inherited by its respawn
    rtps = root.find("p:participant/p:rtps", ns)
    assert rtps.find("p:useBuiltinTransports", ns).text == "false"
    used = rtps.find("p:userTransports/p:transport_id", ns).text
    kinds = {d.find("p:transport_id", ns).text: d.find("p:type", ns).text
             for d in root.findall("p:transport_descriptors/p:transport_descriptor", ns)}
    assert kinds[used] == "UDPv4"
    code = ("import rclpy\nfrom engine_common import dds\ndds.configure()\n"
            f"rclpy.init(domain_id={domain_id})\nn = rclpy.create_node('profile_probe')\n"
            "from std_msgs.msg import Int64\nn.create_publisher(Int64, '/x', 10)\nprint('up')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         env={k: v for k, v in __import__("os").environ.items()
                              if k != dds.PROFILES_ENV})
    assert out.returncode == 0 and "up" in out.stdout, out.stderr
    said = out.stdout + out.stderr      # Fast DDS logs to stdout
    assert "XMLPARSER" not in said and "Error" not in said, said
    # a broken file is what the middleware complains about: the check above can fail
    bad = subprocess.run([sys.executable, "-c", code.replace("dds.configure()\n", "")],
                         capture_output=True, text=True, timeout=60,
                         env={**__import__("os").environ, dds.PROFILES_ENV: "/nonexistent.xml"})
    assert "XMLPARSER" in bad.stdout + bad.stderr


LATE_PEER = """
import subprocess, sys, time
import rclpy
from engine_common import dds
dds.configure()
rclpy.init()
node = rclpy.create_node('early_bird')
time.sleep(1.0)              # our own initial announcements are over before the peer starts
peer = ("import rclpy, sys, time\\nfrom engine_common import dds\\ndds.configure()\\n"
        "rclpy.init()\\nn = rclpy.create_node('late_peer')\\nfrom std_msgs.msg import Int64\\n"
        "n.create_publisher(Int64, sys.argv[1], 10)\\nprint('up', flush=True)\\n"
        "time.sleep(30)\\n")
for trial in range(3):
    topic = f'/late{trial}'     # one per peer: a killed peer's endpoints outlive it (its lease)
    p = subprocess.Popen([sys.executable, '-c', peer, topic], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == 'up'
    t_up = time.monotonic()
    while node.count_publishers(topic) == 0 and time.monotonic() - t_up < 10:
        time.sleep(0.005)
    print(f'{time.monotonic() - t_up:.3f}', flush=True)
    p.kill()
    p.wait()
"""


@pytest.mark.wallclock   # a bound in wall time: alone, not beside pass 1's graphs
def test_a_participant_up_before_the_graph_discovers_a_late_node_within_a_second(domain_id):
    """The graph's monitors (the launcher's watch on the run status, a test's collector) start
    before the nodes. A late participant learns of an earlier one only from its periodic
    announcement, and only then sends it its endpoints: at Fast DDS' 3 s period a short run
    ended before the launcher heard the final status. The profile announces every 0.5 s."""
    env = dict(__import__("os").environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    out = subprocess.run([sys.executable, "-c", LATE_PEER], capture_output=True, text=True,
                         timeout=120, env=env)
    assert out.returncode == 0, out.stderr
    waits = [float(v) for v in out.stdout.split()]
    assert len(waits) == 3 and max(waits) < 1.0, waits


def test_the_announcement_period_the_tools_count_on_is_the_profiles():
    """`topic list`, `node list` and `topic info` trust the graph once it stayed unchanged for
    two announcement periods: the period they assume is the one the profile sets."""
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    period = ET.parse(dds.PROFILE).find(".//f:leaseAnnouncement", ns)
    assert int(period.find("f:sec", ns).text) + int(period.find("f:nanosec", ns).text) / 1e9 \
        == dds.ANNOUNCE_S
    assert dds.discovery_settle_s({dds.PROFILES_ENV: str(dds.PROFILE)}) == 1.2
    # a user's own profile may announce at Fast DDS' default period (3 s): the tools wait longer
    assert dds.discovery_settle_s({dds.PROFILES_ENV: "/elsewhere/profile.xml"}) == 3.2
    assert dds.discovery_settle_s({}) == 3.2
