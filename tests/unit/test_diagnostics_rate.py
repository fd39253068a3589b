"""/diagnostics goes out as diagnostic_updater sends it: once a period and at once on a change,
never once per cycle (msgs.DiagnosticsRate, used by the plant, the estimator, every controller
and the supervisor)."""
from engine_common.msgs import DiagnosticsRate


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_the_first_status_a_change_and_each_period_go_out_and_nothing_else():
    clock = FakeClock()
    rate = DiagnosticsRate(1.0, clock)
    sent = []
    # 80 ms cycles for 3 s: level 0, a warning from 1.0 s to 1.4 s, then 0 again
    for k in range(38):
        clock.t = 100.0 + 0.08 * k
        level = 1 if 1.0 <= 0.08 * k < 1.4 else 0
        if rate.due(level):
            sent.append((k, level))
    assert sent[0] == (0, 0)
    changes = [(k, lv) for k, lv in sent if lv == 1]
    assert changes[0] == (13, 1)                    # the warning at once, not a period later
    assert (18, 0) in sent                          # and its end at once
    # otherwise one a second from the last one sent: 1.44 s + 1 s is cycle 31, the next would
    # be past the end
    assert sent == [(0, 0), (13, 1), (18, 0), (31, 0)]


def test_a_key_may_be_any_value_and_a_repeat_within_the_period_is_not_due():
    clock = FakeClock()
    rate = DiagnosticsRate(1.0, clock)
    assert rate.due(("ecu", 0))
    assert not rate.due(("ecu", 0))
    assert rate.due(("nmpc", 0))                    # the supervisor's active source changed
    clock.t += 0.999
    assert not rate.due(("nmpc", 0))
    clock.t += 0.001
    assert rate.due(("nmpc", 0))
