"""The project's Fast DDS profile (engine_common.dds): set unless the user set one, and accepted
by the middleware."""
import subprocess
import sys
import xml.etree.ElementTree as ET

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
