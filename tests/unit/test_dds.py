"""The project's Fast DDS profile (engine_common.dds): set unless the user set one, and accepted
by the middleware."""
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from engine_common import dds


NS = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_the_profile_is_set_for_the_range_unless_the_user_set_one():
    env = dds.configure({})
    assert env[dds.PROFILES_ENV] == str(dds.PROFILE) and dds.PROFILE.exists()
    local = dds.configure({dds.RANGE_ENV: "LOCALHOST"})
    assert local[dds.PROFILES_ENV] == str(dds.LOCALHOST_PROFILE) and dds.LOCALHOST_PROFILE.exists()
    # a child told SUBNET (two hosts) by a parent that ran on localhost: the profile follows
    moved = dds.configure({dds.RANGE_ENV: "SUBNET", dds.PROFILES_ENV: str(dds.LOCALHOST_PROFILE)})
    assert moved[dds.PROFILES_ENV] == str(dds.PROFILE)
    mine = {dds.PROFILES_ENV: "/etc/my_fastdds.xml", dds.RANGE_ENV: "LOCALHOST"}
    assert dds.configure(mine)[dds.PROFILES_ENV] == "/etc/my_fastdds.xml"


def test_both_profiles_set_the_same_writers_readers_and_udp_only():
    roots = [ET.parse(f).getroot() for f in (dds.PROFILE, dds.LOCALHOST_PROFILE)]
    for tag in ("p:data_writer", "p:data_reader"):
        a, b = (ET.tostring(r.find(tag, NS)) for r in roots)
        assert a == b, tag
    for root in roots:
        hb = root.find("p:data_writer/p:times/p:heartbeatPeriod", NS)
        assert int(hb.find("p:sec", NS).text) == 0 and int(hb.find("p:nanosec", NS).text) <= 10**8
        rtps = root.find("p:participant/p:rtps", NS)
        assert rtps.find("p:useBuiltinTransports", NS).text == "false"
        used = rtps.find("p:userTransports/p:transport_id", NS).text
        kinds = {d.find("p:transport_id", NS).text: d.find("p:type", NS).text
                 for d in root.findall("p:transport_descriptors/p:transport_descriptor", NS)}
        assert kinds[used] == "UDPv4"


PROBE = """
import os, sys, time
import rclpy
from engine_common import dds
dds.init(domain_id=int(sys.argv[1]))
n = rclpy.create_node('profile_probe')
from std_msgs.msg import Int64
n.create_publisher(Int64, '/x', 10)
time.sleep(0.3)
print('range', os.environ.get(dds.RANGE_ENV, ''))
for t in os.listdir('/proc/self/task'):
    print('thread', open(f'/proc/self/task/{t}/comm').read().strip())
"""


@pytest.mark.parametrize("discovery", ["LOCALHOST", "SUBNET"])
def test_a_participant_uses_udp_alone_under_either_range(domain_id, discovery):
    """What the middleware really runs, not only what the file says: under LOCALHOST
    rmw_fastrtps adds shared memory to any profile (a stopped peer then held every writer that
    sent to it), so the participant must show no shared-memory listener, and, still localhost
    only, no multicast listener either."""
    env = {k: v for k, v in __import__("os").environ.items() if k != dds.PROFILES_ENV}
    env[dds.RANGE_ENV] = discovery
    out = subprocess.run([sys.executable, "-c", PROBE, str(domain_id)], capture_output=True,
                         text=True, timeout=60, env=env)
    assert out.returncode == 0, out.stderr
    said = out.stdout + out.stderr      # Fast DDS logs to stdout
    assert "XMLPARSER" not in said and "Error" not in said, said
    threads = [line.split()[1] for line in out.stdout.splitlines() if line.startswith("thread ")]
    assert "dds.ev.0" in threads                    # the listing is Fast DDS' threads
    assert not [t for t in threads if t.startswith("dds.shm")], threads
    multicast = f"dds.udp.{7400 + 250 * domain_id}"  # the domain's discovery multicast port
    assert (multicast in threads) == (discovery == "SUBNET"), threads
    assert f"range {discovery}" in out.stdout        # the environment is left as it was
    # a broken file is what the middleware complains about: the check above can fail
    bad = subprocess.run([sys.executable, "-c", PROBE, str(domain_id)], capture_output=True,
                         text=True, timeout=60, env={**env, dds.PROFILES_ENV: "/nonexistent.xml"})
    assert "XMLPARSER" in bad.stdout + bad.stderr
    # and without the project's init, rmw_fastrtps's own LOCALHOST adds shared memory
    plain = PROBE.replace("dds.init(domain_id=int(sys.argv[1]))",
                          "rclpy.init(domain_id=int(sys.argv[1]))")
    raw = subprocess.run([sys.executable, "-c", plain, str(domain_id)], capture_output=True,
                         text=True, timeout=60, env={**env, dds.RANGE_ENV: "LOCALHOST"})
    assert any(line.startswith("thread dds.shm") for line in raw.stdout.splitlines()), raw.stdout


ROS_TOOL = """
import sys, time
import rclpy
from std_msgs.msg import Int64
rclpy.init(domain_id=int(sys.argv[1]))          # a ROS tool of the user's: rmw's LOCALHOST
n = rclpy.create_node('users_tool')
got = []
n.create_subscription(Int64, '/from_graph', lambda m: got.append(m.data), 10)
pub = n.create_publisher(Int64, '/from_tool', 10)
t_end = time.monotonic() + 20
while time.monotonic() < t_end and not got:
    pub.publish(Int64(data=7))
    rclpy.spin_once(n, timeout_sec=0.1)
print('tool got', got[:1], flush=True)
t_end = time.monotonic() + 2
while time.monotonic() < t_end:           # the graph's side may hear us a little later
    pub.publish(Int64(data=7))
    rclpy.spin_once(n, timeout_sec=0.1)
"""


def test_the_localhost_profile_talks_with_a_plain_ros_participant_on_localhost(domain_id):
    """A user's own ROS tool under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (rmw_fastrtps' own
    configuration, shared memory and UDP) and a participant of the project's localhost profile
    (UDP alone) find each other and exchange messages both ways."""
    import os
    import time
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Int64
    env = {k: v for k, v in os.environ.items() if k != dds.PROFILES_ENV}
    env[dds.RANGE_ENV] = "LOCALHOST"
    tool = subprocess.Popen([sys.executable, "-c", ROS_TOOL, str(domain_id)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ctx = Context()
    dds.init(context=ctx, domain_id=domain_id)
    node = rclpy.create_node("graph_side", context=ctx)
    heard = []
    node.create_subscription(Int64, "/from_tool", lambda m: heard.append(m.data), 10)
    pub = node.create_publisher(Int64, "/from_graph", 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        t_end = time.monotonic() + 25
        while time.monotonic() < t_end and (not heard or tool.poll() is None):
            pub.publish(Int64(data=5))
            ex.spin_once(timeout_sec=0.1)
        out, err = tool.communicate(timeout=30)
    finally:
        if tool.poll() is None:
            tool.kill()
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
    assert heard and heard[0] == 7, (out, err)
    assert "tool got [5]" in out, (out, err)


LATE_PEER = """
import subprocess, sys, time
import rclpy
from engine_common import dds
dds.init()
node = rclpy.create_node('early_bird')
time.sleep(1.0)              # our own initial announcements are over before the peer starts
peer = ("import rclpy, sys, time\\nfrom engine_common import dds\\n"
        "dds.init()\\nn = rclpy.create_node('late_peer')\\nfrom std_msgs.msg import Int64\\n"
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
