"""The fault suite's long scenarios (`engine-mpc faults --long`): the supervised NMPC loop run
for a long time, to find what only shows over hours, a process whose memory grows, a file
descriptor left open each cycle, a bag that falls behind.

- `soak`: 20 paper_1500 profiles back to back in one lockstep run (29,520 cycles).
- `soak_rt`: 10 minutes at 1x real time; the VM's steal time is recorded beside the misses.

Every node's resident memory (VmRSS) and open file descriptors are read from /proc while the run
goes: at cycle 100 (start), at every profile's end and near the run's end. Growth is judged from
the end of warm-up, the first profile's end after the writers' kept history is full
(qos.LOCKSTEP_KEPT, 2000 samples a topic: the second profile's end): by then the model, the
solver and DDS have made what they keep.
"""
from __future__ import annotations

import math
import os
import shutil
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from engine_common import topics
from engine_common.bag import BagReader
from engine_common.loopgraph import PLANT, closed_loop_graph
from engine_common.monitor import Collector
from engine_common.procgraph import ProcessGraph
from engine_common.qos import LOCKSTEP_KEPT
from engine_common.units import cycle_period_s
from engine_interfaces.msg import EngineMeasurement
from engine_sim_node.reference import load

from . import fault_scenarios
from .runner import start_point

SOAK_PROFILES = 20
RT_SECONDS = 600.0
START_CYCLE = 100
RSS_GROWTH = 0.05          # at most 5 % more resident memory at the end than after warm-up
MISS_SHARE = 0.001         # in real time, at most 0.1 % of the cycles missed


@dataclass
class Sample:
    cycle: int
    t_s: float
    rss_kib: dict[str, int] = field(default_factory=dict)
    fds: dict[str, int] = field(default_factory=dict)


def read_proc(pid: int) -> tuple[int, int] | None:
    """(VmRSS in KiB, open file descriptors) of a live process; None once it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            rss = next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))
        return rss, len(os.listdir(f"/proc/{pid}/fd"))
    except (OSError, StopIteration):
        return None


def steal_jiffies() -> tuple[int, int]:
    """(steal, total) CPU time of the whole machine so far, in jiffies (/proc/stat)."""
    with open("/proc/stat") as f:
        fields = [int(x) for x in f.readline().split()[1:]]
    # user nice system idle iowait irq softirq steal guest guest_nice: guest time is already
    # inside user and nice, so it is not added twice
    return fields[7], sum(fields[:8])


def growth_verdicts(warm: Sample, end: Sample, limit: float = RSS_GROWTH) -> list[str]:
    """What grew too much from `warm` to `end` (empty: nothing did): resident memory by more
    than `limit`, or any file descriptor more."""
    bad = []
    for name, rss in sorted(warm.rss_kib.items()):
        if name not in end.rss_kib:
            bad.append(f"{name} was gone by cycle {end.cycle}")
            continue
        if end.rss_kib[name] > rss * (1 + limit):
            bad.append(f"{name}'s memory grew {100 * (end.rss_kib[name] / rss - 1):.1f} % "
                       f"({rss} -> {end.rss_kib[name]} KiB, cycles {warm.cycle}..{end.cycle})")
        if end.fds[name] > warm.fds[name]:
            bad.append(f"{name} holds {end.fds[name] - warm.fds[name]} more file descriptors "
                       f"({warm.fds[name]} -> {end.fds[name]})")
    return bad


def marks(cycles: int, profile_cycles: int) -> list[int]:
    """The cycles at which the processes are sampled: start, every profile's end, near the end
    (50 cycles before it, while every node still runs)."""
    ends = list(range(profile_cycles, cycles - 50, profile_cycles))
    return sorted({START_CYCLE, *ends, cycles - 50})


def warmed_up(profile_cycles: int) -> int:
    """The cycle from which nothing a node holds should grow: the first profile's end at or
    after the writers' kept history is full."""
    return math.ceil(LOCKSTEP_KEPT.depth / profile_cycles) * profile_cycles


def soak_cycles(mode: str, profile_cycles: int, speed_rpm: float, profiles: int) -> int:
    if mode == "lockstep":
        return profiles * profile_cycles
    return math.ceil(RT_SECONDS / cycle_period_s(speed_rpm))


def run_soak(s, domain: int, work: Path, profiles: int = SOAK_PROFILES):
    """Run one long scenario and judge it (fault_scenarios.judge plus the growth and bag checks).
    `profiles` shortens the lockstep soak (the tests' form)."""

    t0 = time.monotonic()
    res = fault_scenarios.Result(s.name, s.mode, s.what)
    base = load(fault_scenarios.PROFILE)
    cycles = soak_cycles(s.mode, base.cycles, float(base.speed_rpm[0]), profiles)
    work.mkdir(parents=True, exist_ok=True)
    profile = str(work / f"{s.name}_profile.csv")
    base.repeated(cycles).to_csv(profile)
    bag = work / s.name
    shutil.rmtree(bag, ignore_errors=True)
    plant = {"mode": s.mode}
    if s.mode == "realtime":
        plant["real_time_factor"] = 1.0
    graph = closed_loop_graph(s.controller, profile, start_point(profile, cycles), cycles=cycles,
                              bag=str(bag), plant=plant)
    # not a lockstep monitor: the plant does not wait for it, it only tells when to sample
    mon = Collector(domain, "soak_sampler", listen={topics.MEASUREMENT: EngineMeasurement})
    pg = ProcessGraph(graph.nodes, domain, log_dir=work / "logs" / s.name)
    todo = marks(cycles, base.cycles)
    samples: list[Sample] = []
    steal0 = steal_jiffies()

    def sample(cycle: int) -> None:
        smp = Sample(cycle, round(time.monotonic() - t0, 1))
        for name, proc in pg.procs.items():
            got = read_proc(proc.pid) if proc.poll() is None else None
            if got is not None:
                smp.rss_kib[name], smp.fds[name] = got
        samples.append(smp)

    def poll() -> None:
        m = mon.messages[topics.MEASUREMENT]
        if m and todo and m[-1].cycle >= todo[0]:
            while todo and m[-1].cycle >= todo[0]:
                todo.pop(0)
            sample(m[-1].cycle)
            # what the sampler heard is not kept: 30,000 measurements would be its own growth
            del m[:-1]
    try:
        pg.start()
        plant_proc = pg.procs[PLANT]
        limit = 3600 if s.mode == "lockstep" else RT_SECONDS * 1.5 + 120
        mon.spin_until(lambda: plant_proc.poll() is not None, limit, poll)
        mon.spin_until(lambda: mon.run_status is not None, 5.0)
    finally:
        pg.stop()
        mon.close()
    steal1 = steal_jiffies()
    steal_share = (steal1[0] - steal0[0]) / max(1, steal1[1] - steal0[1])
    fault_scenarios.read_status(res, mon.run_status)
    ran = mon.run_status.cycles if mon.run_status is not None else 0
    res.notes.append(f"{ran} cycles in {time.monotonic() - t0:.0f} s; the VM's steal time "
                     f"{100 * steal_share:.2f} % of the CPU time over the run")
    if ran < cycles:
        res.notes.append(f"FAIL: the run ended at cycle {ran} of {cycles}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            meas = BagReader(bag).by_cycle(topics.MEASUREMENT)
        res.lost_cycles = ran - len([c for c in meas if c < ran])
    except Exception as exc:  # noqa: BLE001 (reported as a failure of the scenario)
        res.notes.append(f"FAIL: bag unreadable: {exc}")
    if s.mode == "realtime" and res.misses > MISS_SHARE * max(ran, 1):
        res.notes.append(f"FAIL: {res.misses} misses in {ran} cycles, more than "
                         f"{100 * MISS_SHARE:g} %")
    start = next((x for x in samples if x.cycle >= START_CYCLE), None)
    warm = next((x for x in samples if x.cycle >= warmed_up(base.cycles)), None)
    end = samples[-1] if samples else None
    if start is None or warm is None or end is None or end is warm:
        res.notes.append(f"FAIL: too few samples of the processes ({len(samples)})")
    else:
        for label, x in (("start", start), ("warm-up's end", warm), ("end", end)):
            res.notes.append(f"RSS at {label} (cycle {x.cycle}), MiB: " + ", ".join(
                f"{n} {x.rss_kib[n] / 1024:.1f}" for n in sorted(x.rss_kib)))
        res.notes.append("open file descriptors at the end: " + ", ".join(
            f"{n} {end.fds[n]}" for n in sorted(end.fds)))
        res.notes += [f"FAIL: {b}" for b in growth_verdicts(warm, end)]
    res.samples = [vars(x) for x in samples]
    bad = fault_scenarios.judge(s, res)
    res.verdict = "pass" if not bad else "FAIL: " + "; ".join(bad)
    res.wall_s = round(time.monotonic() - t0, 1)
    return res
