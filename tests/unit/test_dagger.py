"""DAgger (collect-imitation --dagger): the clone drives the pure-core closed loop, the NMPC
labels the states the clone reaches from the estimator's state of that run, and the rows join
the table as new segments with their own validation tail."""
import numpy as np

from engine_lstm.artifact import load_artifact
from engine_sim_node.reference import Profile
from imitation_node import dagger
from imitation_node.collect import START
from nmpc_node.closed_loop import NmpcLoop
from nmpc_node.config import NmpcConfig
from test_imitation import random_policy


def _profile(n=30):
    t = np.r_[np.full(12, 200.0), np.full(n + 1 - 12, 280.0)]
    return Profile("t", t, np.full(n + 1, 1500.0))


def test_the_clone_drives_and_the_nmpc_labels_the_states_it_reaches():
    art = load_artifact("paper")
    pol = random_policy(3, gain=0.5)[0]
    rows, summary = dagger.rollout(pol, art, _profile(), START)
    assert rows["x"].shape == (30, 5) and rows["y"].shape == (30, 3)
    # the labels are the NMPC's answers, not the clone's commands: they differ
    assert summary["label_gap"]["fq_mg"] > 0.1
    # row k: measurement k and reference k+1 -> the NMPC's command k+1; the reference column is
    # the profile's demand for the next cycle
    assert np.allclose(rows["x"][:, 0] + rows["x"][:, 1], _profile().torque_ref_nm[1:])
    # where the NMPC drives itself its labels are its commands (the hook changes nothing else)
    log = NmpcLoop(art, NmpcConfig(use_preview=False), _profile(), initial=START).run()
    assert np.array_equal(np.array(log.label), np.array(log.u))


def test_a_round_joins_the_table_as_new_segments_with_a_validation_tail():
    n0 = 10
    table = dict(x=np.zeros((n0, 5)), y=np.zeros((n0, 3)), time_s=np.linspace(0, 1, n0),
                 segment=np.zeros(n0, int), sequence=np.zeros(n0, int), cycle=np.arange(n0),
                 validation=np.zeros(n0, bool), held=np.zeros(n0, bool))
    rows = [dict(x=np.ones((8, 5)), y=np.ones((8, 3)), held=np.zeros(8, bool),
                 speed=np.full(8, 1500.0)) for _ in range(2)]
    out = dagger.aggregate(table, rows, [0.64, 0.64], 0.75)
    assert len(out["x"]) == 26 and set(out["segment"][n0:]) == {1, 2}
    assert np.all(np.diff(out["time_s"]) >= 0)
    # the last quarter of the round's engine time validates: the second segment's tail
    val = out["validation"][n0:]
    assert not val[:8].any() and val[8:].sum() == 4 and val[-1]
    # a sequence never straddles the split
    for s in np.unique(out["sequence"]):
        assert len(set(out["validation"][out["sequence"] == s])) == 1
