"""Ctrl-C and SIGTERM of a node process (engine_common.graph.run_node): before the node spins, a
signal stops it at once; while it spins, the signal is only noted and the loop ends at its next
turn, so that the node's `interrupted` always runs (the plant says there why the run stopped).
A teardown that hangs is ended, with the tracebacks on stderr and the node's own exit code."""
import os
import select
import signal
import subprocess
import sys
import textwrap

import pytest

from engine_common.graph import StopSignal


def test_a_signal_outside_the_spin_loop_interrupts_at_once():
    with pytest.raises(KeyboardInterrupt):
        StopSignal()(signal.SIGINT, None)


def test_a_signal_inside_the_spin_loop_is_noted_not_raised():
    stop = StopSignal()
    stop.deferred = True
    stop(signal.SIGTERM, None)          # returns: no exception inside an executor's callback
    assert stop.pending


BUSY_NODE = textwrap.dedent('''
    import sys
    from std_msgs.msg import Empty
    from engine_common.graph import GraphNode, run_node, steady_timer

    class Busy(GraphNode):
        """The executor calls back into Python all the time (a 1 kHz timer and a topic the
        node hears itself on), so a signal often lands inside a callback."""
        def __init__(self):
            super().__init__("busy_probe")
            self.pub = self.create_publisher(Empty, "/busy", 10)
            self.create_subscription(Empty, "/busy", lambda m: None, 10)
            self.ticks = 0
            steady_timer(self, 0.001, self.tick)

        def tick(self):
            self.pub.publish(Empty())
            self.ticks += 1
            if self.ticks == 1:              # the spin loop runs
                print("spinning", flush=True)

        def interrupted(self, executor):
            print("interrupted", flush=True)

    sys.exit(run_node(Busy))
''')


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_spinning_node_says_it_was_interrupted_and_exits_cleanly(tmp_path, domain_id, signum):
    script = tmp_path / "busy_node.py"
    script.write_text(BUSY_NODE)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    for _ in range(3):
        p = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, env=env)
        try:
            # the first line, or a hung child fails the test rather than hanging it
            assert select.select([p.stdout], [], [], 30)[0], "the node never started spinning"
            assert p.stdout.readline().strip() == "spinning"
            p.send_signal(signum)
            out, err = p.communicate(timeout=30)
        finally:
            if p.poll() is None:
                p.kill()
                p.communicate()
        assert p.returncode == 0 and "interrupted" in out, err[-2000:]


HUNG_TEARDOWN = textwrap.dedent('''
    import sys
    from engine_common import graph
    graph.TEARDOWN_S = 1.0
    class Node(graph.GraphNode):
        def __init__(self):
            super().__init__("hung_teardown")
            self.finish(3)      # what the run came to: the process must still say it
        def destroy_node(self):
            while True:     # holds the GIL, as Fast DDS' spinning participant destruction did
                pass
    sys.exit(graph.run_node(Node, ["hung_teardown"]))
''')


def test_a_teardown_that_hangs_is_ended_with_the_tracebacks_and_the_nodes_own_exit_code(domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    res = subprocess.run([sys.executable, "-c", HUNG_TEARDOWN], env=env, capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 3, res.stderr[-2000:]
    assert "Timeout (0:00:01)!" in res.stderr and "in destroy_node" in res.stderr
    assert "node 'hung_teardown' hung for 1 s in the middleware's teardown" in res.stderr
    assert "leaving with exit code 3" in res.stderr


LOST_LEAVE_TIMER = textwrap.dedent('''
    import sys, time
    from engine_common import graph
    from engine_common.graph import GraphNode, run_node

    class NeverFires:
        def cancel(self):
            pass

    class Leaver(GraphNode):
        """Asks to leave at once, its leave timer lost (as if the executor never ran it)."""
        def __init__(self):
            super().__init__("leaver_probe")
            graph.steady_timer = lambda node, period, callback: NeverFires()
            self.t0 = time.monotonic()
            self.leave(3, within_s=0.2)

    sys.exit(run_node(Leaver))
''')


def test_a_node_whose_leave_timer_never_fires_still_leaves_with_its_code(domain_id):
    """A node that asked to leave (the end of the run) must not outlive its bound: run_node's
    loop ends it if the timer that should have does not."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    res = subprocess.run([sys.executable, "-c", LOST_LEAVE_TIMER], env=env, capture_output=True,
                         text=True, timeout=30)
    assert res.returncode == 3, res.stderr
    assert "its leave timer did not fire: leaving" in res.stderr
