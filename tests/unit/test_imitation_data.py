"""The imitation table export from bags (through engine_common's bag reader) and a short
training run end to end on it."""
import numpy as np
import pytest
from rclpy.serialization import serialize_message

from engine_common import msgs, topics
from engine_common.bag import BagWriter
from engine_interfaces.msg import ControllerStatus
from imitation_node.collect import export_table
from imitation_node.features import features
from imitation_node.policy import NumpyPolicy, PolicyArchitecture, load_policy
from imitation_node.train import load_table, train

NMPC_STATUS = topics.controller_status("nmpc")

TYPES = {topics.MEASUREMENT: "engine_interfaces/msg/EngineMeasurement",
         topics.REFERENCE: "engine_interfaces/msg/TorqueReference",
         topics.COMMAND: "engine_interfaces/msg/ActuatorCommand",
         NMPC_STATUS: "engine_interfaces/msg/ControllerStatus"}


def synthetic_bag(path, n, seed, duplicates=True):
    """A lockstep run as the recorder writes it: measurement k, reference k+1, command k+1; a
    command that follows the torque error (so that a policy can learn it)."""
    rng = np.random.default_rng(seed)
    ref = np.repeat(rng.uniform(120, 320, n // 50 + 2), 50)[:n + 1]
    speed = 1500.0
    torque, t, ns = ref[0], 0.0, [0]

    def put(w, topic, msg):
        ns[0] += 1
        w.write(topic, serialize_message(msg), ns[0])
    with BagWriter(path) as w:
        for topic, typ in TYPES.items():
            w.add_topic(topic, typ)
        for k in range(n + 1):
            out = dict(torque_nm=torque, p_man_pa=1.2e5 + 300 * torque, nox_ppm=1.5 * torque,
                       p_exh_pa=0, t_man_k=0, t_exh_k=0, turbo_speed_rpm=0, air_lambda=0,
                       p_max_pa=0, bsfc_g_per_kwh=0)
            m = msgs.measurement(k, t, speed, out, (0.0, 0.0, 0.0))
            put(w, topics.MEASUREMENT, m)
            if duplicates and k % 7 == 0:    # a re-sent measurement: only the first counts
                put(w, topics.MEASUREMENT, m)
            if k == n:
                break
            put(w, topics.REFERENCE, msgs.reference(k + 1, ref[k + 1], speed, k + 1 == n, "r"))
            fq = 10.0 + 0.15 * ref[k + 1] + 0.05 * (ref[k + 1] - torque)
            put(w, topics.COMMAND, msgs.command(k + 1, fq, 5.0 + 0.01 * torque, 80.0, "nmpc"))
            put(w, NMPC_STATUS, ControllerStatus(cycle=k + 1, held=(k == 3)))
            torque = 0.5 * torque + 0.5 * (fq - 10.0) / 0.15
            t += 0.08
    return path


def test_export_rows_are_measurement_k_reference_k1_command_k1(tmp_path):
    bags = [synthetic_bag(tmp_path / f"seg_{i}", 120, i) for i in range(2)]
    tab = export_table(bags, train_seconds=16.0)
    assert tab["x"].shape == (240, 5) and tab["y"].shape == (240, 3)
    from engine_common.bag import BagReader
    r = BagReader(bags[1])
    meas, refs, cmds = (r.by_cycle(t) for t in (topics.MEASUREMENT, topics.REFERENCE,
                                                topics.COMMAND))
    k = 37
    row = 120 + k
    m = meas[k]
    assert tuple(tab["x"][row]) == features(m.torque_nm, m.nox_ppm, m.p_man_pa,
                                            refs[k + 1].torque_ref_nm, refs[k + 1].speed_rpm)
    assert tuple(tab["y"][row]) == (cmds[k + 1].fq_mg, cmds[k + 1].soi_cad_atdc,
                                    cmds[k + 1].vgt_pct)
    # engine time runs on across segments; the split is by engine time; a sequence never
    # straddles the split
    assert np.all(np.diff(tab["time_s"]) > 0)
    assert np.array_equal(tab["validation"], tab["time_s"] >= 16.0)
    for s in np.unique(tab["sequence"]):
        assert len(set(tab["validation"][tab["sequence"] == s])) == 1
    assert tab["held"].sum() == 2


def test_short_training_writes_a_policy_that_loads_and_reproduces_its_metrics(tmp_path):
    bags = [synthetic_bag(tmp_path / f"seg_{i}", 300, i, duplicates=False) for i in range(3)]
    tab = export_table(bags, train_seconds=48.0)
    np.savez(tmp_path / "table.npz", settings_json="{}", **tab)
    art = train(str(tmp_path / "table.npz"), str(tmp_path / "pol"),
                PolicyArchitecture(8, 8),
                epochs=30, batch=512, lr=0.02, lr_drop_period=150, lr_drop_factor=0.5,
                beta1=0.9, beta2=0.99, l2=1.0, window=60, stride=20, warmup=5, seed=0,
                progress=False, threads=1)
    back = load_policy(tmp_path / "pol")
    assert back.identity == art.identity and back.training["epochs_run"] == 30
    t = load_table(tmp_path / "table.npz")
    val = back.metrics["nrmse_pct"]["validation"]
    assert val["vgt"] is None                       # VGT is constant: no range to normalise by
    assert 0 < val["fq"] < 50
    from imitation_node.train import split_nrmse
    assert split_nrmse(back, t) == back.metrics["nrmse_pct"]
    # same seed, same artifact
    art2 = train(str(tmp_path / "table.npz"), str(tmp_path / "pol2"),
                 PolicyArchitecture(8, 8),
                 epochs=30, batch=512, lr=0.02, lr_drop_period=150, lr_drop_factor=0.5,
                 beta1=0.9, beta2=0.99, l2=1.0, window=60, stride=20, warmup=5, seed=0,
                 progress=False, threads=1)
    assert art2.identity == art.identity
    assert NumpyPolicy(back).simulate(t.x[:10]).shape == (10, 3)


def test_missing_table_is_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="collect-imitation"):
        load_table(tmp_path / "none.npz")
