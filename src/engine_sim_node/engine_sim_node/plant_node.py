"""`engine_sim_node`: the engine simulation model as the plant of the graph.

Publishes /clock and /engine/measurement once per cycle, /engine/run_status (latched) and
/diagnostics; takes commands from /engine/command and its speed from /reference. Lockstep mode
(default) follows the lockstep protocol of docs/design.md; real-time mode steps on a wall-clock
timer with a zero-order hold and counts late commands as deadline misses.

Command authority: with the run's key in its environment (engine_common.auth) the plant applies
only commands whose tag verifies, and rejects, counts and logs the rest; publishers of
/engine/command other than the supervisor are reported. With `supervisor` set it watches the
supervisor's status: if the supervisor dies or has no command left to give, the plant runs one
last cycle in the safe state (limits.PLANT_SAFE_STATE) and ends the run with an error status.
"""
from __future__ import annotations

import time

from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks

from engine_common import auth, msgs, outcome, qos, topics
from engine_common.graph import (Alarm, GraphNode, Param, ReadinessMonitor, declare_params,
                                 publish_clock, run_node)
from engine_common.limits import FQ_MG, PLANT_SAFE_STATE, SOI_CAD_ATDC, SPEED_RPM, VGT_PCT
from engine_common.lockstep import (LogBudget, RecorderGate, SilenceWatchdog, missing_nodes,
                                    missing_roles)
from engine_common.units import cycle_period_s
from engine_interfaces.msg import (ActuatorCommand, EngineMeasurement, RunStatus,
                                   SupervisorStatus, TorqueReference)
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Int64

from .plant import PlantCore, RealtimeSchedule

PARAMS = (
    Param("mode", "lockstep", "lockstep (reproducible co-simulation) or realtime", read_only=True),
    Param("real_time_factor", 1.0, "realtime mode: sim seconds per wall second", (0.01, 100.0)),
    Param("lockstep_timeout_s", 0.0, "lockstep: give up waiting for a cycle's inputs after this "
          "long, hold the last command and count a miss (0: wait forever)", (0.0, 3600.0)),
    Param("resend_period_s", 1.0, "lockstep: re-send the last measurement after this silence",
          (0.05, 60.0)),
    Param("recorder_wait_s", 10.0, "lockstep: a recorder that loses liveliness mid-run holds "
          "the run this long for a respawned one to continue the bag, which then misses "
          "nothing; past it the run goes on without (0: at once)", (0.0, 3600.0),
          read_only=True),
    Param("stall_warn_s", 5.0, "lockstep: warn, naming the awaited node, this often", (0.1, 600.0)),
    Param("startup_timeout_s", 30.0, "abort when the graph is not ready after this long",
          (0.5, 3600.0)),
    Param("startup_settle_s", 0.5, "wait this long after the graph is ready before cycle 0",
          (0.0, 10.0)),
    Param("expected_roles", [], "lockstep roles that must announce readiness before the run "
          "starts (reference, controller, estimator, recorder, monitor, ...; a role listed "
          "twice needs two nodes)"),
    Param("expected_nodes", [], "node names that must announce readiness before the run starts "
          "(besides expected_roles)"),
    Param("command_source", "", "without a command key: accept commands only with this source "
          "field (empty: any)"),
    Param("supervisor", "", "node name of the command supervisor to watch (empty: none)",
          read_only=True),
    Param("supervisor_dead_confirm_s", 0.5, "the supervisor's liveliness lost this long (and "
          "not back) ends the run in the safe state; in real time the plant holds its last "
          "command meanwhile (0: at once)", (0.0, 60.0)),
    Param("initial_fq_mg", 40.0, "initial steady state: main fuel quantity [mg]",
          (FQ_MG.lo, FQ_MG.hi)),
    Param("initial_soi_cad_atdc", 2.0, "initial steady state: main SOI [CAD aTDC]",
          (SOI_CAD_ATDC.lo, SOI_CAD_ATDC.hi)),
    Param("initial_vgt_pct", 85.0, "initial steady state: VGT rate [%]", (VGT_PCT.lo, VGT_PCT.hi)),
    Param("initial_speed_rpm", 1500.0, "initial steady state: speed [rpm]",
          (SPEED_RPM.lo, SPEED_RPM.hi)),
    Param("noise_seed", -1, "seed of the measurement noise; -1 turns noise off", (-1, 2**31 - 1)),
    Param("linger_s", 1.0, "after the end of the run, exit once every reader acknowledged the final "
          "status, or after this long at most", (0.0, 60.0),
          live=True),
)


class EngineSimNode(GraphNode):
    def __init__(self):
        super().__init__("engine_sim_node")
        from .esm import EngineModel  # heavy import after rclpy init: --help stays fast
        p = declare_params(self, PARAMS)
        self.p = p
        if p["mode"] not in ("lockstep", "realtime"):
            self.get_logger().error(f"mode must be 'lockstep' or 'realtime', got '{p['mode']}'")
            self.finish(2)
            return
        self.lockstep = p["mode"] == "lockstep"
        try:
            self.key = auth.key_from_env()
        except auth.BadKey as exc:
            self.get_logger().error(f"refused: {exc}")
            self.finish(2)
            return
        noise = p["noise_seed"] >= 0
        model = EngineModel(noise=noise, seed=p["noise_seed"] if noise else None)
        if model.backend_note:    # the numpy form: its last bits depend on this CPU
            self.get_logger().warn(model.backend_note)
        self.core = PlantCore(model, (p["initial_fq_mg"], p["initial_soi_cad_atdc"],
                                      p["initial_vgt_pct"]), p["initial_speed_rpm"])
        self.refs: dict[int, TorqueReference] = {}
        self.final_cycle: int | None = None
        self.foreign = self.late = self.duplicates = self.unauthenticated = self.overruns = 0
        self.clock_started = True
        self.foreign_endpoints: dict[str, str] = {}      # gid -> node, reported once
        self.supervisor_status: SupervisorStatus | None = None
        self.supervisor_seen = False
        self.supervisor_lost_at: float | None = None   # its liveliness lost, not yet confirmed
        self.reproducible = True
        self.final_sent = False       # a done run status went out
        self.miss_log, self.auth_log = LogBudget(), LogBudget(20, 100)
        self.running = self.done = False
        self.last_measurement = None

        self.pub_clock = self.create_publisher(Clock, topics.CLOCK, qos.CLOCK)
        self.pub_meas = self.create_publisher(EngineMeasurement, topics.MEASUREMENT,
                                              qos.LOCKSTEP_KEPT)
        self.pub_status = self.create_publisher(RunStatus, topics.RUN_STATUS, qos.LATCHED)
        self.pub_diag = self.create_publisher(msgs.DiagnosticArray, topics.DIAGNOSTICS,
                                              qos.DIAGNOSTICS)
        self.diag_rate = msgs.DiagnosticsRate()
        # malformed bytes on either topic are counted and logged, and the node lives; one on
        # /engine/command is a rejected command besides (counted in the run status)
        self.create_checked_subscription(ActuatorCommand, topics.COMMAND, self.on_command,
                                         qos.LOCKSTEP, on_malformed=self.on_malformed_command)
        self.create_checked_subscription(TorqueReference, topics.REFERENCE, self.on_reference,
                                         qos.LOCKSTEP)
        self.recorder = RecorderGate(wait_s=p["recorder_wait_s"])
        self.recorder_wait = Alarm(self, self.on_recorder_wait_over)
        if self.lockstep:   # real time waits for nobody
            self.create_subscription(
                Int64, topics.RECORDED, self.on_recorded, qos.LOCKSTEP_WATCHED,
                event_callbacks=SubscriptionEventCallbacks(
                    liveliness=lambda info: self.on_recorder_liveliness(info.alive_count)))
        if p["supervisor"]:
            self.create_subscription(
                SupervisorStatus, topics.SUPERVISOR_STATUS, self.on_supervisor,
                qos.LOCKSTEP_WATCHED, event_callbacks=SubscriptionEventCallbacks(
                    liveliness=lambda info: self.on_supervisor_liveliness(info.alive_count)))
            self.create_timer(1.0, self.check_endpoints)
            self.supervisor_confirm = Alarm(self, self.confirm_supervisor_dead)
        if self.key is None and p["supervisor"]:
            self.get_logger().warn(f"{auth.KEY_ENV} is not set: commands are not "
                                   "authenticated (any publisher with the right source counts)")
        self.readiness = ReadinessMonitor(self)
        self.watchdog = SilenceWatchdog(p["resend_period_s"], p["stall_warn_s"],
                                        p["lockstep_timeout_s"])
        self.t_start = time.monotonic()
        self.t_ready: float | None = None
        self._publish_status(done=False, reason="waiting for the graph")
        self.startup_timer = self.create_timer(0.05, self.check_startup)
        self.get_logger().info(
            f"plant in {p['mode']} mode, waiting for roles {list(p['expected_roles']) or 'none'}"
            f" and nodes {list(p['expected_nodes']) or 'none'}")

    # -- start-up ------------------------------------------------------------------------
    def _startup_missing(self) -> list[str]:
        missing = [f"a {r} node" for r in missing_roles(list(self.p["expected_roles"]),
                                                        self.readiness.ready,
                                                        self.readiness.roles)]
        missing += [f"node {n}" for n in missing_nodes(list(self.p["expected_nodes"]),
                                                       self.readiness.ready)]
        if self.count_publishers(topics.COMMAND) == 0:
            missing.append(f"a publisher of {topics.COMMAND}")
        if self.count_publishers(topics.REFERENCE) == 0:
            missing.append(f"a publisher of {topics.REFERENCE}")
        if self.pub_meas.get_subscription_count() == 0:
            missing.append(f"a subscriber of {topics.MEASUREMENT}")
        return missing

    def check_startup(self) -> None:
        missing = self._startup_missing()
        if not missing:
            # a node announces itself once it sees its publishers; the publishers' side of the
            # match may lag a little: settle so that cycle 0's answers reach every listener
            now = time.monotonic()
            self.t_ready = self.t_ready or now
            if now - self.t_ready < self.p["startup_settle_s"]:
                return
            self.startup_timer.cancel()
            self.start_run()
        else:
            self.t_ready = None
        if missing and time.monotonic() - self.t_start > self.p["startup_timeout_s"]:
            self.startup_timer.cancel()
            reason = "start-up timeout, graph not ready: missing " + ", ".join(missing)
            self.get_logger().error(reason)
            self.done = True
            self._publish_status(done=True, reason=reason, result=outcome.ABORTED)
            self.create_timer(0.3, lambda: self.finish(1))

    def start_run(self) -> None:
        self.running = True
        self._publish_status(done=False, reason="running")
        try:
            first = self.core.start()
        except Exception as exc:
            self.abort(f"plant model failed at the initial point: {type(exc).__name__}: {exc}")
            return
        self.publish_cycle(first)
        # both modes: the first measurement may reach a listener whose match lags the graph's
        # view of it; without a re-send a real-time run would wait for its first command forever
        self.watchdog.arm(time.monotonic())
        self.watchdog_timer = self.create_timer(0.05, self.on_watchdog)
        if not self.lockstep:
            # the clock starts with the first command: the engine holds its initial steady
            # state until the controllers have answered once (their first answer costs more
            # than any later one: nothing is warm yet)
            self.clock_started = False
            self.schedule = RealtimeSchedule()
            self.alarm = Alarm(self, self.on_realtime_tick)

    # -- inputs --------------------------------------------------------------------------
    def on_command(self, msg: ActuatorCommand) -> None:
        if self.done:
            return
        if self.key is not None:
            if not auth.verified(self.key, msg):
                self.unauthenticated += 1
                why = (f"unauthenticated command for cycle {msg.cycle} (source '{msg.source}') "
                       "rejected")
                self.core.reject(why)
                # every one is counted; the log says the first 20, then every 100th
                if self.auth_log.hit():
                    self.get_logger().warn(f"{why} ({self.unauthenticated} so far)")
                return
        elif self.p["command_source"] and msg.source != self.p["command_source"]:
            self.foreign += 1
            return
        if not self.running or (not self.lockstep and msg.cycle < self.core.expected_cycle):
            self.late += 1   # real time: already stepped with the held command (a counted miss)
            return
        check = self.core.offer(msg.cycle, (msg.fq_mg, msg.soi_cad_atdc, msg.vgt_pct), msg.source)
        if check.kind == "duplicate":
            self.duplicates += 1
        elif check.kind == "rejected":
            self.get_logger().warn(f"command rejected: {check.reason}")
        if self.lockstep:
            self.try_step()
        elif not self.clock_started:
            self.start_clock()

    def on_malformed_command(self, topic: str, error: str) -> None:
        if not self.done:
            self.core.reject(f"malformed command on {topic} rejected ({error})")

    def start_clock(self) -> None:
        if self.core.has_command and self.core.expected_cycle in self.refs:
            self.clock_started = True
            self.step(self.refs[self.core.expected_cycle].speed_rpm)
            self.schedule.start(time.monotonic(), self._period())
            if not self.done:
                self.alarm.at(self.schedule.next_deadline)

    def on_reference(self, msg: TorqueReference) -> None:
        if self.done:
            return
        self.refs[msg.cycle] = msg
        if msg.final:
            self.final_cycle = msg.cycle
        if self.lockstep and self.running:
            self.try_step()
        elif self.running and not self.clock_started:
            self.start_clock()

    # -- the recorder ----------------------------------------------------------------------
    def on_recorded(self, msg: Int64) -> None:
        self.recorder.acknowledge(msg.data)
        if self.running and not self.done:
            self.try_step()

    def on_recorder_liveliness(self, alive_count: int) -> None:
        was, now = self.recorder.alive, time.monotonic()
        self.recorder.set_alive(alive_count > 0, now)
        if not self.running or self.done:
            return
        if was and not self.recorder.alive:
            if self.recorder.waiting(now):
                self.get_logger().warn(
                    f"the recorder lost liveliness at cycle {self.core.cycle}: holding the run "
                    f"up to {self.recorder.wait_s:g} s for a respawned one")
                self.recorder_wait.at(now + self.recorder.wait_s)
            else:
                self.get_logger().warn(f"the recorder lost liveliness at cycle "
                                       f"{self.core.cycle}: the run goes on without it")
            self.try_step()
        elif self.recorder.alive and not was and self.recorder_wait.when is not None:
            self.recorder_wait.cancel()
            self.get_logger().info(f"a recorder is back at cycle {self.core.cycle} (written up "
                                   f"to {self.recorder.recorded}): the run goes on with it")
            self.try_step()

    def on_recorder_wait_over(self) -> None:
        if self.running and not self.done and not self.recorder.alive:
            self.get_logger().warn(f"no recorder came back within {self.recorder.wait_s:g} s: "
                                   f"the run goes on at cycle {self.core.cycle} without one, "
                                   "and the bag misses what comes now")
            self.try_step()

    # -- the supervisor --------------------------------------------------------------------
    def on_supervisor(self, msg: SupervisorStatus) -> None:
        self.supervisor_status = msg
        if self.running and not self.done and not msg.active and not msg.primary_alive \
                and not msg.fallback_alive:
            self.safe_abort(f"no controller left alive at cycle {msg.cycle}: {msg.reason}")

    def on_supervisor_liveliness(self, alive_count: int) -> None:
        if alive_count > 0:
            self.supervisor_seen = True
            if self.supervisor_lost_at is not None:
                self.supervisor_lost_at = None
                self.supervisor_confirm.cancel()
                self.get_logger().info(f"the command supervisor is alive again at cycle "
                                       f"{self.core.cycle}")
        elif self.supervisor_seen and self.running and not self.done:
            # DDS has reported a live, idle supervisor's liveliness lost for a moment while the
            # machine was busy (a respawned controller starting on 2 cores): confirmed first
            wait = self.p["supervisor_dead_confirm_s"]
            self.supervisor_lost_at = time.monotonic()
            self.get_logger().warn(f"the command supervisor lost liveliness at cycle "
                                   f"{self.core.cycle}: the safe state unless it is back within "
                                   f"{wait:g} s")
            if wait > 0:
                self.supervisor_confirm.at(self.supervisor_lost_at + wait)
            else:
                self.confirm_supervisor_dead()

    def confirm_supervisor_dead(self) -> None:
        if self.supervisor_lost_at is not None and self.running and not self.done:
            self.safe_abort("the command supervisor lost liveliness (killed or stalled)")

    def check_endpoints(self, final: bool = False) -> None:
        """Report publishers of /engine/command that are not the supervisor (their commands
        are rejected unless signed with the run's key). DDS may know an endpoint before the
        ROS graph names its node: such a one waits for a later check, and the final check
        (the run's end) reports it as it is."""
        sup = self.p["supervisor"].lstrip("/")
        for info in self.get_publishers_info_by_topic(topics.COMMAND):
            gid = bytes(info.endpoint_gid).hex()
            if info.node_name.lstrip("/") == sup or gid in self.foreign_endpoints:
                continue
            if not final and (not info.node_name or "_UNKNOWN_" in info.node_name):
                continue
            who = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
            self.foreign_endpoints[gid] = who
            self.get_logger().warn(f"foreign publisher on {topics.COMMAND}: node {who} "
                                   f"(endpoint {gid[:16]}...); only the supervisor's signed "
                                   "commands are applied")

    def safe_abort(self, reason: str) -> None:
        """One last cycle in the safe state, on the record, then the run ends with an error."""
        if self.done:
            return
        self.core.force(PLANT_SAFE_STATE, "safe", f"safe state: {reason}")
        k1 = self.core.expected_cycle
        ref = self.refs.get(k1)
        self.final_cycle = None       # this cycle ends the run as aborted, not as done
        self.step(ref.speed_rpm if ref else self.last_measurement.speed_rpm)
        if self.done:                 # the model failed on the safe cycle: already aborted
            return
        self.abort(f"aborted in the safe state at cycle {self.core.cycle}: {reason}")

    # -- stepping ------------------------------------------------------------------------
    def try_step(self) -> None:
        k1 = self.core.expected_cycle
        if self.core.has_command and k1 in self.refs and \
                self.recorder.open_for(k1, time.monotonic()):
            self.step(self.refs[k1].speed_rpm)

    def step(self, speed_rpm: float) -> None:
        k1 = self.core.expected_cycle
        try:
            result = self.core.step(speed_rpm)
        except Exception as exc:  # a model failure ends the run with a status, not a traceback
            self.abort(f"plant model failed at cycle {k1}: {type(exc).__name__}: {exc}")
            return
        for c in [c for c in self.refs if c <= k1]:
            del self.refs[c]
        self.publish_cycle(result)
        if self.final_cycle is not None and result.cycle >= self.final_cycle:
            self.end_run()
        elif self.lockstep:
            self.watchdog.arm(time.monotonic())

    def publish_cycle(self, r) -> None:
        publish_clock(self.pub_clock, msgs.stamp(r.t_s))
        m = msgs.measurement(r.cycle, r.t_s, r.speed_rpm, r.outputs, r.applied, **r.flags)
        self.last_measurement = m
        self.pub_meas.publish(m)
        level = 1 if (r.flags["clamped"] or r.flags["held"] or r.flags["rejected"]) else 0
        if not self.diag_rate.due(level):
            return
        self.pub_diag.publish(msgs.diagnostics(
            "engine_sim_node: plant", "esm", level, r.flags["reason"] or "ok",
            {"cycle": r.cycle, "speed_rpm": r.speed_rpm, "rejected_count": self.core.rejected_count,
             "miss_count": self.core.miss_count, "duplicates_ignored": self.duplicates,
             "foreign_commands": self.foreign, "late_commands": self.late,
             "unauthenticated_commands": self.unauthenticated,
             "foreign_publishers": len(self.foreign_endpoints),
             "malformed_messages": sum(self.malformed.values()),
             "plant_overruns": self.overruns}, r.t_s))

    def _awaited(self) -> str:
        k1 = self.core.expected_cycle
        parts = []
        if not self.core.has_command:
            pubs = sorted({i.node_name for i in self.get_publishers_info_by_topic(topics.COMMAND)})
            parts.append(f"command {k1} from {', '.join(pubs) or 'no publisher'}")
        if k1 not in self.refs:
            pubs = sorted({i.node_name for i in self.get_publishers_info_by_topic(topics.REFERENCE)})
            parts.append(f"reference {k1} from {', '.join(pubs) or 'no publisher'}")
        if self.recorder.waiting(time.monotonic()):
            parts.append("a respawned recorder (the last one lost liveliness; written up to "
                         f"measurement {self.recorder.recorded})")
        elif not self.recorder.open_for(k1, time.monotonic()):
            parts.append(f"the recorder's acknowledgement of measurement "
                         f"{k1 - 1 - self.recorder.window} "
                         f"(last: {self.recorder.recorded})")
        return " and ".join(parts)

    def on_watchdog(self) -> None:
        if self.done or not self.watchdog.armed:
            return
        if not self.lockstep and self.clock_started:
            # real time: the schedule counts late commands from here on
            self.watchdog.disarm()
            self.watchdog_timer.cancel()
            return
        ev = self.watchdog.poll(time.monotonic())
        if ev.timeout and self.lockstep:   # real time waits for its first command (re-sent)
            awaited = self._awaited()
            self.core.count_miss(f"lockstep timeout after {ev.waited_s:.2f} s waiting for {awaited}")
            self.reproducible = False
            self.get_logger().warn(f"lockstep timeout: holding, waited for {awaited}")
            k1 = self.core.expected_cycle
            ref = self.refs.get(k1)
            self.step(ref.speed_rpm if ref else self.last_measurement.speed_rpm)
            return
        if ev.stall:
            self.get_logger().warn(f"stalled {ev.waited_s:.1f} s at cycle {self.core.cycle}: "
                                   f"waiting for {self._awaited()}")
        if ev.resend and self.last_measurement is not None:
            self.pub_meas.publish(self.last_measurement)

    def _period(self) -> float:
        ref = self.refs.get(self.core.expected_cycle)
        speed = ref.speed_rpm if ref else self.last_measurement.speed_rpm
        return cycle_period_s(SPEED_RPM.clamp(speed)) / self.p["real_time_factor"]

    def on_realtime_tick(self) -> None:
        if self.done:
            return
        tick = self.schedule.tick(time.monotonic(), self.core.has_command, self._period())
        if tick.overrun:
            self.overruns += 1
            self.get_logger().warn(f"plant {1e3 * tick.behind_s:.0f} ms behind its schedule at "
                                   f"cycle {self.core.expected_cycle}: schedule restarted")
        if tick.action != "step":
            # "drain": a command that arrived in time may still be queued (this process waited
            # for the CPU): the single-threaded executor runs a ready timer before ready
            # subscriptions, and the events executor runs events in arrival order, so the
            # alarm re-armed for now fires behind the queued command in both
            self.alarm.at(tick.at)
            return
        k1 = self.core.expected_cycle
        if tick.miss:
            self.core.count_miss(f"deadline miss: command {k1} late")
            if self.miss_log.hit():   # counted apart from the plant's own overruns above
                self.get_logger().warn(f"deadline miss at cycle {k1}: no command in time, "
                                       f"holding the last one ({self.core.miss_count} so far)")
        ref = self.refs.get(k1) or (self.refs[max(self.refs)] if self.refs else None)
        self.step(ref.speed_rpm if ref else self.last_measurement.speed_rpm)
        if not self.done:
            self.alarm.at(self.schedule.after_step(tick, time.monotonic(), self._period()))

    # -- end of run ----------------------------------------------------------------------
    def counts(self) -> outcome.Counts:
        sup = self.supervisor_status
        return outcome.Counts(sup.fallback_cycles if sup else 0, self.core.miss_count,
                              self.core.rejected_count, self.overruns, self.reproducible)

    def _publish_status(self, done: bool, reason: str, result: str = outcome.RUNNING) -> None:
        sup = self.supervisor_status
        msg = RunStatus(cycle=max(self.core.cycle, 0), done=done, cycles=self.core.cycle + 1,
                        misses=self.core.miss_count, rejected=self.core.rejected_count,
                        reproducible=self.reproducible, mode=self.p["mode"], reason=reason,
                        fallback_cycles=sup.fallback_cycles if sup else 0,
                        switches=sup.switch_count if sup else 0, outcome=result,
                        overruns=self.overruns)
        msg.header.stamp = msgs.stamp(self.core.t_s)
        self.pub_status.publish(msg)
        self.final_sent = self.final_sent or done

    def abort(self, reason: str) -> None:
        self.done = True
        self.watchdog.disarm()
        self.get_logger().error(reason)
        self._publish_status(done=True, reason=reason, result=outcome.ABORTED)
        self.leave(1, self.p["linger_s"])

    def interrupted(self, executor) -> None:
        """Stopped from outside (Ctrl-C, a launch shutting down, a timeout) before the run's
        end: the run status says aborted, and the recorder (stopped after us) keeps it."""
        if self.final_sent:
            return
        if self.done:   # the end was reached; its status waited for the supervisor's last word
            self._finish_run()
        else:
            self.done = True
            reason = (f"interrupted at cycle {self.core.cycle} (the plant was stopped before "
                      "the final reference)" if self.running else "interrupted during start-up")
            self.get_logger().error(reason)
            self._publish_status(done=True, reason=reason, result=outcome.ABORTED)
        # the status must reach every reader (the recorder) before this process goes: a sample
        # lost on its way is repaired only while its writer lives
        self.pub_status.wait_for_all_acked(Duration(seconds=1.0))
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:      # let the latched status reach the recorder
            executor.spin_once(timeout_sec=0.05)

    def end_run(self) -> None:
        self.done = True
        self.watchdog.disarm()
        if self.p["supervisor"]:
            # a short run may end before the 1 s endpoint check saw a foreign publisher
            self.check_endpoints()
        # the supervisor's status of the last cycle follows its command: wait for it (a little)
        # so that the final status counts the last cycle too
        t0 = time.monotonic()

        def when_heard():
            sup = self.supervisor_status
            if self.p["supervisor"] and (sup is None or sup.cycle < self.core.cycle) \
                    and time.monotonic() - t0 < 1.0:
                return
            timer.cancel()
            self._finish_run()
        timer = self.create_timer(0.01, when_heard)

    def _finish_run(self) -> None:
        if self.p["supervisor"]:
            self.check_endpoints(final=True)
        counts = self.counts()
        result = outcome.final_outcome(True, counts)
        self._publish_status(done=True, reason=outcome.FINAL_REASON, result=result)
        sup = self.supervisor_status
        extra = (f", {sup.fallback_cycles} cycles on the fallback {sup.fallback}, "
                 f"{sup.switch_count} switches" if sup else "")
        text = (f"run {outcome.describe(result, '', counts)}: {self.core.cycle} cycles, "
                f"{self.core.miss_count} misses, {self.overruns} plant overruns, "
                f"{self.core.rejected_count} rejected commands{extra}")
        if self.malformed:
            text += "; malformed messages dropped: " + ", ".join(
                f"{n} on {t}" for t, n in sorted(self.malformed.items()))
        if result == outcome.DONE:
            self.get_logger().info(text)
        else:
            self.get_logger().warn(text)
        self.leave(0, self.p["linger_s"])


def main(args=None) -> int:
    return run_node(EngineSimNode, args, prog="engine_sim_node", description=__doc__.strip(),
                    params=PARAMS)
