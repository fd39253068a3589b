"""The graph across two hosts: plant, reference, supervisor, ECU and recorder on one network
namespace, the state estimator and the NMPC on another, joined by a veth pair (DDS over the
link, discovery with ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET). Lockstep makes the result
independent of where the nodes run: the run must equal the one-host run, value for value."""
import time

import pytest

from engine_common import netns, topics
from engine_common.bag import BagReader
from engine_common.loopgraph import PLANT, closed_loop_graph
from engine_common.procgraph import ProcessGraph
from engine_mpc.compare import read_run
from engine_mpc.runner import start_point

WHY = netns.unavailable()
pytestmark = pytest.mark.skipif(bool(WHY), reason=f"two hosts need network namespaces: {WHY}")
CYCLES = 120
ON_B = {"state_estimator_node", "nmpc_node"}


def graph(bag):
    return closed_loop_graph("nmpc", "paper_1500", start_point("paper_1500", CYCLES),
                             cycles=CYCLES, bag=str(bag))


def test_the_closed_loop_across_two_hosts_equals_the_one_host_run(tmp_path, domain_id,
                                                                  new_domain):
    one = graph(tmp_path / "one_host")
    with ProcessGraph(one.nodes, domain_id) as g:
        deadline = time.monotonic() + 240
        while g.procs[PLANT].poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
    two = graph(tmp_path / "two_hosts")
    with netns.Link() as link:
        codes = netns.run_split(link, two.nodes, ON_B, new_domain(),
                                log_dir=tmp_path / "logs")
        crossed = link.bytes_received("b")
    assert codes[PLANT] == 0, codes
    assert crossed > 50_000, crossed     # the NMPC's inputs came over the link

    a, b = BagReader(tmp_path / "one_host"), BagReader(tmp_path / "two_hosts")
    for topic in (topics.MEASUREMENT, topics.COMMAND, topics.controller_command("nmpc")):
        ma, mb = a.by_cycle(topic), b.by_cycle(topic)
        assert sorted(ma) == sorted(mb) and len(ma) >= CYCLES, topic
        for c in ma:   # every field but the wall-clock header and solve times
            for f in ma[c].get_fields_and_field_types():
                if f in ("header", "auth_tag"):
                    continue
                va, vb = getattr(ma[c], f), getattr(mb[c], f)
                assert list(va) == list(vb) if hasattr(va, "__len__") and not isinstance(
                    va, str) else va == vb, (topic, c, f)
    ra, rb = read_run(tmp_path / "one_host"), read_run(tmp_path / "two_hosts")
    for k in ("cum_nox_ppm", "avg_nox_ppm", "load_error_pct", "cum_fq_g", "avg_fq_mg"):
        assert ra.summary[k] == rb.summary[k], k
    assert ra.outcome == rb.outcome == "done"
