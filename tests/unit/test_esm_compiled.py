"""The compiled engine model (esm/compiled.py, csrc/esm.c) against its definition, the numpy form.

What a user relies on: the plant node, data generation and the pure-core loops step the compiled
cycle; the numpy form is the model as docs/esm.md writes it. Driven by the same recorded command
sequences, the two agree on every measurement to 1e-9 of the quantity's scale (measured: ~1e-13),
from the same settled state; bad commands are handled alike; the compiled batch equals single
engines exactly; a parameter layout out of step with EngineParams is refused, not misread.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from engine_common import topics
from engine_common.msgs import command_values
from engine_sim_node.esm import BatchEngineModel, EngineModel, EngineParams, OUTPUT_NAMES
from engine_sim_node.esm import compiled

from bags import NMPC, REF

pytestmark = pytest.mark.skipif(compiled.available() is not None,
                                reason=f"no compiled ESM here: {compiled.available()}")


def recorded_commands(bag, cycles: int):
    from engine_common.bag import BagReader
    r = BagReader(bag)
    meas = r.by_cycle(topics.MEASUREMENT)
    cmds = [(m.fq_mg, m.soi_cad_atdc, m.vgt_pct, m.speed_rpm) for c, m in sorted(meas.items())]
    return cmds[0], cmds[1:cycles + 1]


def agree(a, b, scale: dict[str, float], rel: float = 1e-9) -> list[str]:
    bad = []
    for n in OUTPUT_NAMES:
        x, y = getattr(a, n), getattr(b, n)
        if math.isinf(x) or math.isinf(y):
            if x != y:
                bad.append(f"{n}: {x} vs {y}")
            continue
        if abs(x - y) > rel * scale[n]:
            bad.append(f"{n}: {x!r} vs {y!r}")
    return bad


@pytest.mark.parametrize("bag", [NMPC, REF / "paper_1200_nmpc_speed"])
def test_the_compiled_cycle_equals_the_numpy_form_on_recorded_commands(bag):
    first, cmds = recorded_commands(bag, 250)
    a, b = EngineModel(backend="numpy"), EngineModel(backend="compiled")
    assert (a.backend, b.backend) == ("numpy", "compiled")
    outs_a, outs_b = [a.reset(*first)], [b.reset(*first)]
    for c in cmds:
        outs_a.append(a.step(*c))
        outs_b.append(b.step(*c))
    # the scale of each quantity over the run: a difference of pressures near zero (PMEP) is
    # judged against the pressures' size, not its own
    scale = {n: max(abs(getattr(o, n)) for o in outs_a if math.isfinite(getattr(o, n)))
             for n in OUTPUT_NAMES}
    scale["pmep_pa"] = max(scale["p_man_pa"], scale["p_exh_pa"])
    worst = 0.0
    for k, (x, y) in enumerate(zip(outs_a, outs_b)):
        bad = agree(x, y, scale)
        assert not bad, f"cycle {k}: {bad}"
        worst = max(worst, max(abs(getattr(x, n) - getattr(y, n)) / scale[n]
                               for n in OUTPUT_NAMES if math.isfinite(getattr(x, n))))
    assert worst > 0.0        # two forms really ran (their last bits differ)
    assert np.allclose(a.get_state(), b.get_state(), rtol=1e-9, atol=0)


def test_steady_states_agree_across_the_map():
    rng = np.random.default_rng(5)
    n = 12
    u = (rng.uniform(15, 75, n), rng.uniform(-2, 11, n), rng.uniform(70, 100, n),
         rng.uniform(1000, 2000, n))
    oa, sa, da = BatchEngineModel(n, backend="numpy").steady_state_with_state(*u)
    ob, sb, db = BatchEngineModel(n, backend="compiled").steady_state_with_state(*u)
    assert (da == db).all()
    np.testing.assert_allclose(sb, sa, rtol=1e-9)
    for name in ("torque_nm", "p_man_pa", "nox_ppm", "bsfc_g_per_kwh", "t_exh_k"):
        np.testing.assert_allclose(getattr(ob, name), getattr(oa, name), rtol=1e-9)


def test_bad_commands_are_handled_as_the_numpy_form_handles_them():
    a, b = EngineModel(backend="numpy"), EngineModel(backend="compiled")
    a.reset(40, 4, 85, 1500)
    b.reset(40, 4, 85, 1500)
    for cmd in [(math.nan, 2.0, 85.0, 1500.0), (math.inf, -math.inf, 200.0, 1500.0),
                (46.0, 2.0, 85.0, math.nan), (1e9, 50.0, -5.0, 9000.0)]:
        x, y = a.step(*cmd), b.step(*cmd)
        assert all(math.isfinite(getattr(y, n)) for n in ("torque_nm", "p_man_pa", "nox_ppm"))
        assert not agree(x, y, {n: max(abs(getattr(x, n)), 1.0) for n in OUTPUT_NAMES})


def bits(x) -> bytes:
    """The IEEE bit patterns: -0.0 is not 0.0, and a NaN must be the same NaN (csrc/esm.c writes
    one NaN for every NaN)."""
    return np.asarray(x, dtype=np.float64).tobytes()


def test_the_compiled_batch_equals_single_engines_exactly():
    """A batch runs its engines two at a time, their steps interleaved (csrc/esm.c, "one
    cycle"), the odd one alone: each engine is the bits of its run alone, at speeds (so
    air-path sub-step counts) that differ within a pair."""
    rng = np.random.default_rng(9)
    n = 5
    u0 = (rng.uniform(20, 70, n), rng.uniform(-2, 11, n), rng.uniform(70, 100, n),
          rng.uniform(1000, 2000, n))
    batch = BatchEngineModel(n, backend="compiled")
    out_b = [batch.reset(*u0)]
    seq = [(rng.uniform(10, 80, n), rng.uniform(-2, 11, n), rng.uniform(70, 100, n),
            rng.uniform(1000, 2000, n)) for _ in range(8)]
    out_b += [batch.step(*u) for u in seq]
    for i in range(n):
        m = EngineModel(backend="compiled")
        out_s = [m.reset(*(x[i] for x in u0))] + [m.step(*(x[i] for x in u)) for u in seq]
        for ob, os_ in zip(out_b, out_s):
            for name in OUTPUT_NAMES:
                assert bits(getattr(ob, name)[i]) == bits(getattr(os_, name)), name


def test_a_bad_command_in_a_batch_leaves_the_other_engine_of_its_pair_alone():
    """Engines share a pair's loop: one whose command or speed is not finite, or out of every
    range, changes nothing in its partner's bits, and gives its own alone-run's bits, NaNs
    included (the compiler may give a NaN another sign in a pair than alone: the C writes one
    NaN for every NaN)."""
    p = EngineParams()
    one = compiled.CompiledPhysics(p, OUTPUT_NAMES, threads=1)
    good = (40.0, 2.0, 80.0, 1500.0)
    bad = [(math.nan, 2.0, 80.0, 1500.0), (40.0, 2.0, 80.0, math.nan), (40.0, 2.0, 80.0, 0.0),
           (1e9, 50.0, -5.0, 9000.0), (40.0, math.inf, 80.0, 1200.0)]
    rows = [r for b in bad for r in (b, good, good, b)]      # first and second of a pair
    cols = [np.array(c, dtype=float) for c in zip(*rows)]
    s0, _, _ = one.steady(*(np.full(len(rows), v) for v in good))
    s_b, o_b, _ = one.cycle(s0, *cols, p.j_turbo_kgm2, p.v_im_m3)
    for i, row in enumerate(rows):
        s_1, o_1, _ = one.cycle(s0[i:i + 1], *(np.array([v]) for v in row), p.j_turbo_kgm2,
                                p.v_im_m3)
        assert bits(s_b[i]) == bits(s_1[0]), (i, row)
        assert all(bits(o_b[k][i]) == bits(o_1[k][0]) for k in OUTPUT_NAMES), (i, row)
    assert any(math.isnan(o_b["torque_nm"][i]) for i in range(len(rows)))   # NaN rows are in


@pytest.mark.parametrize("threads", [2, 3, 8])
def test_a_batch_split_over_threads_is_the_same_bits_as_on_one(threads):
    """Data generation and calibration run their batches on every CPU: the split must not show
    in a single bit (each thread has its own model handle and scratch arrays)."""
    rng = np.random.default_rng(11)
    n = 37     # not a multiple of any split
    u0 = (rng.uniform(20, 70, n), rng.uniform(-2, 11, n), rng.uniform(70, 100, n),
          rng.uniform(1000, 2000, n))
    seq = [(rng.uniform(10, 80, n), rng.uniform(-2, 11, n), rng.uniform(70, 100, n),
            rng.uniform(1000, 2000, n)) for _ in range(6)]
    p = EngineParams()
    one, many = (compiled.CompiledPhysics(p, OUTPUT_NAMES, threads=t) for t in (1, threads))
    assert len(compiled.chunks(n, threads)) == min(threads, n // compiled.MIN_PER_THREAD) > 1
    (s1, o1, d1), (s2, o2, d2) = one.steady(*u0), many.steady(*u0)
    assert np.array_equal(s1, s2) and np.array_equal(d1, d2)
    assert all(np.array_equal(o1[k], o2[k]) for k in OUTPUT_NAMES)
    for u in seq:
        (s1, o1, _), (s2, o2, _) = (m.cycle(s, *u, p.j_turbo_kgm2, p.v_im_m3)
                                    for m, s in ((one, s1), (many, s2)))
        assert np.array_equal(s1, s2)
        assert all(np.array_equal(o1[k], o2[k], equal_nan=True) for k in OUTPUT_NAMES)


def test_the_thread_count_comes_from_the_environment_or_the_cpus():
    assert compiled.default_threads({}) >= 1
    assert compiled.default_threads({compiled.THREADS_ENV: "3"}) == 3
    for bad in ("0", "-1", "two"):
        with pytest.raises(ValueError, match=compiled.THREADS_ENV):
            compiled.default_threads({compiled.THREADS_ENV: bad})
    assert compiled.chunks(7, 2) == [(0, 7)]            # too few engines to split
    assert compiled.chunks(9, 2) == [(0, 4), (4, 9)]


def test_a_parameter_set_is_read_by_name():
    """A change of EngineParams that esm.c has not followed is refused at load, naming both."""
    import dataclasses
    lib, _ = compiled._load()
    names = lib.esm_param_names().decode().split()
    assert names == [f.name for f in dataclasses.fields(EngineParams)]
    p = EngineParams(ht_mult=1.5, nox_mult=1.2)
    a = EngineModel(params=p, backend="numpy").reset(46, 2, 85, 1500)
    b = EngineModel(params=p, backend="compiled").reset(46, 2, 85, 1500)
    assert abs(a.torque_nm - b.torque_nm) <= 1e-9 * abs(a.torque_nm)
    assert abs(a.nox_ppm - b.nox_ppm) <= 1e-9 * abs(a.nox_ppm)
    assert b.nox_ppm != EngineModel(backend="compiled").reset(46, 2, 85, 1500).nox_ppm


def test_traces_come_from_the_numpy_form():
    m = EngineModel(backend="compiled")
    m.reset(46, 2, 85, 1500)
    tr = m.closed_cycle_trace(46, 2, 85, 1500)
    assert tr["p_trace"].shape[1] == tr["theta"].size > 100


def test_the_recorded_commands_are_the_applied_ones():
    """The helper reads what the plant applied (measurement k's fields) from a reference bag."""
    from engine_common.bag import BagReader
    first, cmds = recorded_commands(NMPC, 5)
    cmd = BagReader(NMPC).by_cycle(topics.COMMAND)
    assert [tuple(c[:3]) for c in cmds[:3]] == [command_values(cmd[k]) for k in (1, 2, 3)]
