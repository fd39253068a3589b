"""engine-mpc compare on synthetic bags: one message per cycle, cycles 1..N, the paper's tables,
and clear errors naming the bag."""
import json

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from engine_common import metrics, topics
from engine_mpc import compare
from engine_common.bag import BagWriter
from engine_interfaces.msg import (ActuatorCommand, ControllerStatus, EngineMeasurement,
                                   RunStatus, TorqueReference)

NMPC_STATUS = topics.controller_status("nmpc")
ECU_STATUS = topics.controller_status("ecu")

TYPES = {topics.MEASUREMENT: "engine_interfaces/msg/EngineMeasurement",
         topics.REFERENCE: "engine_interfaces/msg/TorqueReference",
         topics.COMMAND: "engine_interfaces/msg/ActuatorCommand",
         ECU_STATUS: "engine_interfaces/msg/ControllerStatus",
         NMPC_STATUS: "engine_interfaces/msg/ControllerStatus",
         topics.RUN_STATUS: "engine_interfaces/msg/RunStatus"}
CLEAN = dict(done=True, outcome="done", reason="final reference reached")


def synthetic(rng, n, source, profile, nox_scale=1.0):
    ref = rng.uniform(150, 300, n + 1)
    return dict(n=n, source=source, profile=profile, ref=ref,
                torque=ref + rng.normal(0, 5, n + 1), nox=nox_scale * rng.uniform(200, 500, n + 1),
                fq=rng.uniform(30, 50, n + 1), ms=rng.uniform(0.01, 5, n + 1))


def write_bag(path, run, duplicates=True, topics_=None, final=True, status=True, end=CLEAN):
    """Cycle k: measurement k, then reference k+1, command k+1, status k+1 (lockstep order);
    duplicates: every 10th measurement re-sent with garbage (only the first counts); `end`: the
    fields of the plant's final run status (None: no run status)."""
    names = topics_ or [topics.MEASUREMENT, topics.REFERENCE, topics.COMMAND, topics.RUN_STATUS]
    st = ECU_STATUS if run["source"] == "ecu" else NMPC_STATUS
    if status:
        names = names + [st]
    t = [0]

    def put(w, topic, msg):
        if topic in names:
            t[0] += 1
            w.write(topic, serialize_message(msg), t[0])
    with BagWriter(path) as w:
        for topic in names:
            w.add_topic(topic, TYPES[topic])
        n = run["n"]
        for k in range(n + 1):
            m = EngineMeasurement(cycle=k, torque_nm=run["torque"][k], nox_ppm=run["nox"][k],
                                  fq_mg=run["fq"][k], speed_rpm=1500.0, p_man_pa=1.5e5)
            put(w, topics.MEASUREMENT, m)
            if duplicates and k % 10 == 0:
                put(w, topics.MEASUREMENT, EngineMeasurement(cycle=k, torque_nm=1e6, nox_ppm=1e6,
                                                             fq_mg=1e6))
            if k < n:
                put(w, topics.REFERENCE, TorqueReference(
                    cycle=k + 1, torque_ref_nm=run["ref"][k + 1], speed_rpm=1500.0,
                    final=final and k + 1 == n, profile=run["profile"]))
                put(w, topics.COMMAND, ActuatorCommand(cycle=k + 1, fq_mg=run["fq"][k + 1],
                                                       source=run["source"]))
                put(w, st, ControllerStatus(cycle=k + 1, solve_time_ms=run["ms"][k + 1]))
        if end is not None:
            put(w, topics.RUN_STATUS, RunStatus(cycle=n, cycles=n + 1, reproducible=True, **end))
    return path


def expected(run):
    k = slice(1, run["n"] + 1)
    return dict(cum_nox_ppm=run["nox"][k].sum(), avg_nox_ppm=run["nox"][k].mean(),
                load_error_pct=100 * np.abs(run["torque"][k] - run["ref"][k]).sum() / run["ref"][k].sum(),
                cum_fq_g=run["fq"][k].sum() / 1000, avg_fq_mg=run["fq"][k].mean(),
                exec_mean_ms=run["ms"][k].mean(), exec_max_ms=run["ms"][k].max())


@pytest.fixture
def two_runs(tmp_path):
    rng = np.random.default_rng(1)
    ecu = synthetic(rng, 50, "ecu", "paper_1500")
    nmpc = synthetic(rng, 50, "nmpc", "paper_1500", nox_scale=0.7)
    return [(write_bag(tmp_path / "a", ecu), ecu), (write_bag(tmp_path / "b", nmpc), nmpc)]


def test_rows_count_cycles_1_to_n_once_each(two_runs):
    runs = compare.load_runs([b for b, _ in reversed(two_runs)])
    assert [r.controller for r in runs] == ["ecu", "nmpc"]      # benchmark first
    for r, (_, run) in zip(runs, two_runs):
        exp = expected(run)
        assert r.n == 50 and r.profile == "paper_1500"
        for key, value in exp.items():
            assert r.summary[key] == pytest.approx(value, rel=1e-12), key


def test_change_vs_benchmark_follows_the_paper(two_runs):
    runs = compare.load_runs([b for b, _ in two_runs])
    (ch,) = compare.changes(runs)
    bm, x = runs[0].summary, runs[1].summary
    assert ch["nox_pct"] == pytest.approx(100 * (x["avg_nox_ppm"] - bm["avg_nox_ppm"]) / bm["avg_nox_ppm"])
    assert ch["fq_pct"] == pytest.approx(100 * (x["cum_fq_g"] - bm["cum_fq_g"]) / bm["cum_fq_g"])
    assert ch["load_error_points"] == pytest.approx(bm["load_error_pct"] - x["load_error_pct"])
    # the paper's own numbers: LSTM-NMPC at 1500 rpm, 1.90 % vs BM 3.95 % -> +2.05 points
    assert metrics.load_error_change_points(1.90, 3.95) == pytest.approx(2.05)


def test_cli_writes_tables_figures_and_json(two_runs, tmp_path, capsys):
    out = tmp_path / "cmp"
    assert compare.main([str(b) for b, _ in two_runs] + ["--out", str(out), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [tuple(r) for r in rows] == [compare.JSON_KEYS] * 2
    assert [r["controller"] for r in rows] == ["ecu", "nmpc"]
    assert rows[1]["avg_nox_ppm"] == pytest.approx(expected(two_runs[1][1])["avg_nox_ppm"])
    for f in ("results.md", "results.csv", "change_vs_benchmark.csv", "paper_1500.png",
              "paper_1500_zoom.png"):
        assert (out / f).stat().st_size > 0, f
    md = (out / "results.md").read_text()
    assert "| Benchmark ECU |" in md and "| LSTM-NMPC (paper configuration) |" in md and "load error [points]" in md
    assert compare.main([str(two_runs[0][0]), "--no-files"]) == 0
    assert "| Benchmark ECU |" in capsys.readouterr().out


def test_zoom_window_is_the_papers_when_it_fits():
    assert compare.zoom_window("paper_1500", np.zeros(1477)) == (800, 1050)
    assert compare.zoom_window("paper_1200", np.zeros(1477)) == (450, 650)
    ref = np.r_[np.nan, np.full(59, 200.0), np.full(60, 300.0)]    # step at cycle 60 of 119
    lo, hi = compare.zoom_window("paper_1500", ref)
    assert lo < 60 < hi <= 119


def test_missing_corrupt_and_incomplete_bags_are_named(tmp_path, capsys):
    rng = np.random.default_rng(2)
    run = synthetic(rng, 20, "ecu", "p")
    cases = {
        "missing": (tmp_path / "nope", "does not exist"),
        "no_topics": (write_bag(tmp_path / "nt", run, topics_=[topics.MEASUREMENT], status=False),
                      "lacks topic(s) /reference, /engine/command"),
        "cut": (write_bag(tmp_path / "cut", run, final=False), "incomplete run"),
    }
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "corrupt_0.mcap").write_bytes(b"this is not an mcap file at all")
    cases["corrupt"] = (corrupt, "not an MCAP file")
    for name, (path, needle) in cases.items():
        with pytest.raises(compare.CompareError) as exc:
            compare.read_run(path)
        assert str(path) in str(exc.value) and needle in str(exc.value), (name, exc.value)
    assert compare.main([str(tmp_path / "nope"), "--no-files"]) == 1
    err = capsys.readouterr().err
    assert "engine-mpc compare: error:" in err and "nope" in err


def test_two_bags_of_the_same_run_are_refused(tmp_path):
    rng = np.random.default_rng(3)
    run = synthetic(rng, 10, "ecu", "p")
    a, b = write_bag(tmp_path / "a", run), write_bag(tmp_path / "b", run)
    with pytest.raises(compare.CompareError, match="both ecu on p"):
        compare.load_runs([a, b])


def test_only_clean_runs_are_compared_unless_degraded_ones_are_asked_for(tmp_path, capsys):
    rng = np.random.default_rng(4)
    ecu = synthetic(rng, 20, "ecu", "p")
    nmpc = synthetic(rng, 20, "nmpc", "p")
    clean = write_bag(tmp_path / "ecu", ecu)
    degraded = write_bag(tmp_path / "deg", nmpc, end=dict(CLEAN, outcome="degraded",
                                                           fallback_cycles=7, misses=1))
    aborted = write_bag(tmp_path / "ab", nmpc, end=dict(
        done=True, outcome="aborted", reason="aborted in the safe state at cycle 12: no "
        "controller left alive"))
    running = write_bag(tmp_path / "run", nmpc, end=dict(done=False, outcome="running"))
    untold = write_bag(tmp_path / "none", nmpc, end=None)
    with pytest.raises(compare.CompareError, match=r"degraded \(7 fallback cycles, 1 deadline "
                       r"misses\); compare takes clean runs only \(--allow-degraded"):
        compare.read_run(degraded)
    for bag, needle in ((aborted, "aborted in the safe state"), (running, "still running"),
                        (untold, "no run status recorded")):
        for allow in (False, True):
            with pytest.raises(compare.CompareError, match="never compared") as exc:
                compare.read_run(bag, allow_degraded=allow)
            assert needle in str(exc.value)
    # v1 statuses (no outcome field): a done run with misses is degraded all the same
    v1 = write_bag(tmp_path / "v1", nmpc, end=dict(done=True, misses=3,
                                                    reason="final reference reached"))
    with pytest.raises(compare.CompareError, match="3 deadline misses"):
        compare.read_run(v1)

    out = tmp_path / "cmp"
    assert compare.main([str(clean), str(degraded), "--out", str(out)]) == 1
    assert "--allow-degraded" in capsys.readouterr().err
    assert compare.main([str(clean), str(degraded), "--out", str(out), "--allow-degraded",
                         "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["outcome"] for r in rows] == ["done", "degraded"]
    md = (out / "results.md").read_text()
    assert "| LSTM-NMPC (paper configuration) (degraded) |" in md and "7 fallback cycles" in md
    assert "LSTM-NMPC (paper configuration) (degraded)" in md.split("Change vs the benchmark ECU")[1]
    assert "degraded" in (out / "results.csv").read_text()
