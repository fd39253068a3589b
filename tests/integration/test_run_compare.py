"""End to end: `engine-mpc run` on shortened paper profiles for the available controllers, then the
table of `engine-mpc compare` against metrics recomputed here from the bags with `rosbags`."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from engine_common import topics
from engine_common.procgraph import isolated_env
from engine_mpc.runner import main_job_controllers, unavailable

CONTROLLERS = main_job_controllers()

BIN = Path(sys.executable).parent
CYCLES = 120
PROFILES = ("paper_1500", "paper_1200")
STATUS = {c: topics.controller_status(c) for c in CONTROLLERS}


def engine_mpc(domain, *args, timeout=900):
    return subprocess.run([str(BIN / "engine-mpc"), *args], env=isolated_env(domain),
                          capture_output=True, text=True, timeout=timeout)


def read_with_rosbags(bag: Path) -> dict[str, dict[int, object]]:
    """First message per cycle of every topic, decoded by rosbags from the bag's own schemas."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    out: dict[str, dict[int, object]] = {}
    with Reader(bag) as reader:
        for c in reader.connections:
            if c.msgtype.startswith("engine_interfaces/"):
                store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        for c, _, data in reader.messages():
            msg = store.deserialize_cdr(data, c.msgtype)
            if hasattr(msg, "cycle"):
                out.setdefault(c.topic, {}).setdefault(msg.cycle, msg)
    return out


def independent_row(bag: Path) -> dict:
    t = read_with_rosbags(bag)
    meas, refs, cmds = t["/engine/measurement"], t["/reference"], t["/engine/command"]
    (controller,) = {c.source for c in cmds.values()}
    (profile,) = {r.profile for r in refs.values()}
    n = max(refs)
    ks = range(1, n + 1)
    nox = np.array([meas[k].nox_ppm for k in ks])
    tq = np.array([meas[k].torque_nm for k in ks])
    ref = np.array([refs[k].torque_ref_nm for k in ks])
    fq = np.array([meas[k].fq_mg for k in ks])
    ms = np.array([t[STATUS[controller]][k].solve_time_ms for k in ks])
    return dict(controller=controller, profile=profile, n=n, cum_nox_ppm=nox.sum(),
                avg_nox_ppm=nox.mean(), load_error_pct=100 * np.abs(tq - ref).sum() / ref.sum(),
                cum_fq_g=fq.sum() / 1000, avg_fq_mg=fq.mean(), exec_mean_ms=ms.mean(),
                exec_max_ms=ms.max(), start=(meas[0].fq_mg, meas[0].soi_cad_atdc, meas[0].vgt_pct),
                sources={meas[k].command_source for k in ks})


@pytest.fixture(scope="module")
def main_job(tmp_path_factory, new_domain):
    out = tmp_path_factory.mktemp("main_job")
    controllers = [c for c in CONTROLLERS if not unavailable(c)]
    domain = new_domain()
    # two runs at a time, as the README's main job: domains `domain` and `domain + 1`
    res = engine_mpc(domain, "run", "--profiles", ",".join(PROFILES), "--cycles", str(CYCLES),
                     "--out", str(out), "--jobs", "2")
    return out, controllers, res, domain


def test_run_records_one_bag_per_profile_and_controller(main_job):
    out, controllers, res, _ = main_job
    assert res.returncode == 0, res.stderr[-3000:]
    for p in PROFILES:
        for c in controllers:
            assert (out / f"{p}_{c}" / "metadata.yaml").exists(), (p, c)
            assert f"[run] {p}_{c}: done" in res.stderr
            assert f"[run] {p}_{c}: cycle {CYCLES}/{CYCLES} (100 %" in res.stderr   # progress
    for f in ["results.md", "results.csv", "change_vs_benchmark.csv", "results.json"] + \
            [f"{p}{z}.png" for p in PROFILES for z in ("", "_zoom")]:
        assert (out / "comparison" / f).stat().st_size > 0, f
    assert "| Benchmark ECU |" in res.stdout          # the table is printed


def test_compare_table_matches_metrics_recomputed_from_the_bags(main_job):
    out, controllers, res, domain = main_job
    assert res.returncode == 0, res.stderr[-3000:]
    bags = sorted(str(b.parent) for b in out.glob("*/metadata.yaml"))
    cmp = engine_mpc(domain, "compare", *bags, "--json", "--no-files", timeout=120)
    assert cmp.returncode == 0, cmp.stderr
    rows = {(r["controller"], r["profile"]): r for r in json.loads(cmp.stdout)}
    assert set(rows) == {(c, p) for c in controllers for p in PROFILES}
    starts = {}
    for bag in bags:
        exp = independent_row(Path(bag))
        row = rows[(exp["controller"], exp["profile"])]
        assert exp["n"] == CYCLES
        assert exp["sources"] == {exp["controller"]}     # the plant took only that controller
        for key in ("cum_nox_ppm", "avg_nox_ppm", "load_error_pct", "cum_fq_g", "avg_fq_mg",
                    "exec_mean_ms", "exec_max_ms"):
            assert row[key] == pytest.approx(exp[key], rel=1e-9), (bag, key)
        starts.setdefault(exp["profile"], set()).add(exp["start"])
    assert all(len(s) == 1 for s in starts.values()), starts    # same start for every controller


def test_run_on_a_csv_profile_and_refusals(tmp_path, domain_id):
    csv = tmp_path / "steps.csv"
    rows = ["cycle,torque_ref_nm,speed_rpm"] + [
        f"{k},{200.0 if k < 20 else 280.0},1400.0" for k in range(41)]
    csv.write_text("\n".join(rows) + "\n")
    res = engine_mpc(domain_id, "run", "--profiles", str(csv), "--controllers", "ecu",
                     "--out", str(tmp_path / "b"), timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert (tmp_path / "b" / "steps_ecu" / "metadata.yaml").exists()
    assert "(1400 rpm, 40 cycles)" in res.stdout
    bad = engine_mpc(domain_id, "run", "--controllers", "ecu,foo", "--out", str(tmp_path / "c"))
    assert bad.returncode == 2 and "unknown controller 'foo'" in bad.stderr
    for c in CONTROLLERS:
        why = unavailable(c)
        if why:     # a controller that is not built or trained is refused, saying why
            r = engine_mpc(domain_id, "run", "--controllers", c, "--out", str(tmp_path / "d"))
            assert r.returncode == 2 and why in r.stderr
