"""The closed-loop graph, composed once: plant, reference player, the primary controller (with
its estimator where it has one), the benchmark ECU as its live fallback, the command supervisor
that alone publishes /engine/command, and a bag recorder and/or in-process monitors.

`engine-mpc run`, `collect-imitation`, `demo`, the ECU and imitation evaluators and the
integration tests all build their graph here; `closed_loop.launch.yaml` (package engine_mpc)
describes the same graph, and a test holds the two equal. Controllers are plug-ins: each package
registers a `ControllerSpec` in the entry-point group `engine-mpc.controllers`, so this module
names none of them (docs/design.md, "Adding a controller").
"""
from __future__ import annotations

import socket
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Callable

from . import auth, topics
from .ament import package_share
from .procgraph import NodeSpec, resolve_executable

GROUP = "engine-mpc.controllers"
PLANT = "engine_sim_node"
REFERENCE = "reference_node"
RECORDER = "bag_recorder"
RECORDER_RESPAWN_DELAY_S = 0.5
SUPERVISOR = "command_supervisor"
REPLAYER = "bag_replayer"
# the package of the recorder and the replayer (the project's rosbag2 nodes)
TOOLS_PACKAGE = "ros_tools"
LIVE = "live_bridge"            # the live view (package live_bridge_node): a passive listener
SUPERVISOR_PACKAGE = "supervisor_node"
#: the nodes of every closed-loop graph, whatever its controller (procgraph.warm)
COMMON_NODES = (PLANT, REFERENCE, SUPERVISOR, RECORDER)
FALLBACK = "ecu"
# what every closed-loop bag holds besides the controllers' own commands and statuses
# (not /clock: nothing in the graph runs on sim time; the plant publishes it while it is heard)
RECORDED = (topics.MEASUREMENT, topics.REFERENCE, topics.COMMAND, topics.RUN_STATUS,
            topics.READY)


@dataclass(frozen=True)
class ControllerNode:
    """One process of a controller. `options` are the graph options (artifact, policy,
    maps_file, ...) passed to it as parameters of the same name."""

    name: str
    executable: str
    role: str = "controller"
    options: tuple[str, ...] = ()
    # the topic a controller node publishes its command on, when not its own
    # /controller/<name>/command (the graph remaps it there, or to /engine/command unsupervised)
    command_topic: str = ""
    # (option, parameter): an option passed under another parameter name (two controllers on
    # one executable, each with an option of its own)
    renames: tuple[tuple[str, str], ...] = ()
    # (option, value): what the node gets when the option is left empty
    defaults: tuple[tuple[str, str], ...] = ()

    def params(self, options: dict) -> dict:
        """The node's parameters from the graph's options."""
        ren, dflt = dict(self.renames), dict(self.defaults)
        return {ren.get(o, o): options.get(o, "") or dflt.get(o, "") for o in self.options}


@dataclass(frozen=True)
class Baseline:
    """A controller the others are compared against, in a table of their changes vs it."""

    title: str       # the table's heading
    short: str       # its name in the table's formulas ("BM")
    csv: str         # the file of the table (compare --out)


@dataclass(frozen=True)
class ControllerSpec:
    """What the graph needs to know of a controller; the controller's package registers one."""

    name: str                         # command `source`, status topic /<name>/status, bag suffix
    label: str                        # its row in the comparison tables
    package: str
    nodes: tuple[ControllerNode, ...]
    preview: int = 0                  # cycles of reference preview it uses beyond k+1
    color: str = ""                   # its line in the comparison figures
    order: int = 100                  # its place in the tables
    in_main_job: bool = True          # part of `engine-mpc run`'s default set
    unavailable: Callable[[dict], str] | None = None   # options -> why it cannot run ('' if it can)
    watch: tuple[str, ...] = ()       # more topics whose publishers must stay alive (estimator)
    # (option, help): what each of its nodes' options is, for `engine-mpc run --OPTION` and
    # the launch files' args
    option_help: tuple[tuple[str, str], ...] = ()
    # the others' changes vs it make a table of `compare` (the paper's two: the benchmark ECU,
    # the LPV-MPC); a baseline's own row is in the tables of the baselines before it alone
    baseline: Baseline | None = None

    @property
    def status_topic(self) -> str:
        return topics.controller_status(self.name)

    @property
    def command_topic(self) -> str:
        return topics.controller_command(self.name)

    @property
    def watch_topics(self) -> list[str]:
        """The watched topics' names (a `watch` entry may be TOPIC=pkg/msg/Type)."""
        return [w.partition("=")[0] for w in self.watch]

    @property
    def roles(self) -> list[str]:
        return [n.role for n in self.nodes]

    @property
    def options(self) -> list[str]:
        return list(dict.fromkeys(o for n in self.nodes for o in n.options))

    def why_unavailable(self, options: dict | None = None) -> str:
        for n in self.nodes:
            try:
                resolve_executable(n.executable, self.package)
            except FileNotFoundError:
                return f"{n.executable} is not installed"
        return self.unavailable(dict(options or {})) if self.unavailable else ""


class UnknownController(KeyError):
    def __str__(self) -> str:
        return self.args[0]


# plug-ins that failed to load, by entry-point name: the reason, for the error that names them
BROKEN: dict[str, str] = {}


def controllers() -> dict[str, ControllerSpec]:
    """Every registered controller, in table order."""
    found: dict[str, ControllerSpec] = {}
    for ep in entry_points(group=GROUP):
        try:
            spec = ep.load()
        except Exception as exc:   # a broken plug-in must not hide the others
            BROKEN[ep.name] = f"{ep.value}: {type(exc).__name__}: {exc}"
            continue
        found.setdefault(spec.name, spec)
    return dict(sorted(found.items(), key=lambda kv: (kv[1].order, kv[0])))


def all_options() -> dict[str, str]:
    """Every registered controller's graph options, each with its help (the first spec that
    gives one): `engine-mpc run`'s flags."""
    out: dict[str, str] = {}
    for spec in controllers().values():
        helps = dict(spec.option_help)
        for o in spec.options:
            if not out.get(o):
                out[o] = helps.get(o, "")
    return out


def controller(name: str) -> ControllerSpec:
    table = controllers()
    if name not in table:
        why = f"; its plug-in failed to load ({BROKEN[name]})" if name in BROKEN else ""
        raise UnknownController(f"unknown controller '{name}' (known: "
                                f"{', '.join(table) or 'none'}){why}")
    return table[name]


@dataclass
class LoopGraph:
    """A closed-loop graph: the node specs, in start order, and what the plant waits for."""

    controller: ControllerSpec
    nodes: list[NodeSpec] = field(default_factory=list)

    def node(self, name: str) -> NodeSpec:
        return next(n for n in self.nodes if n.name == name)


def closed_loop_graph(ctrl: ControllerSpec | str, profile: str, start: tuple, *, cycles: int = 0,
                      bag: str | None = None, record: list[str] | None = None,
                      monitors: list[str] = (), options: dict | None = None,
                      preview: int | None = None, reference: dict | None = None,
                      plant: dict | None = None, node_params: dict | None = None,
                      supervised: bool = True, key: str | None = None,
                      respawn: bool = False, live: dict | None = None) -> LoopGraph:
    """The graph of one closed-loop run.

    start: (speed_rpm, fq_mg, soi_cad_atdc, vgt_pct), the plant's initial steady state.
    bag: record into this folder (bag_recorder, `record` topics: default RECORDED, the
    supervisor's status and every controller's command and status); monitors: names of
    in-process lockstep monitors (role `monitor`) the plant also waits for; options: artifact /
    policy / maps_file ... for the controllers' nodes ('' or absent: their committed default);
    preview: the reference preview (default: the controller's); reference / plant / node_params:
    extra parameters (node_params by node name).
    supervised: the command supervisor forwards the controller's commands, with the benchmark ECU
    as live fallback, signed with `key` (default: a new one), which only the plant and the
    supervisor get (engine_common.auth); False: the controller talks to the plant directly (the
    plant demo, the plant's own tests). respawn: restart the controller's nodes when they die.
    live: add the live view's bridge with these parameters (host, port, ...; {} for its
    defaults); nothing waits for it.
    """
    spec = controller(ctrl) if isinstance(ctrl, str) else ctrl
    fallback = fallback_of(spec, supervised)
    options = _checked_options(spec, options, graph_options(spec, supervised))
    speed, fq, soi, vgt = (float(v) for v in start)
    roles = plant_roles(spec, fallback, supervised, bag is not None) + ["monitor"] * len(monitors)
    extra = dict(node_params or {})
    plant_params = dict(plant or {})
    mode = plant_params.pop("mode", "lockstep")
    rtf = float(plant_params.pop("real_time_factor", 1.0))
    secret = {auth.KEY_ENV: key or auth.new_key()} if supervised else {}
    nodes = [NodeSpec(PLANT, PLANT, dict(
        expected_roles=roles, command_source="" if supervised else spec.name,
        supervisor=SUPERVISOR if supervised else "", initial_fq_mg=fq,
        initial_soi_cad_atdc=soi, initial_vgt_pct=vgt, initial_speed_rpm=speed,
        mode=mode, real_time_factor=rtf, **plant_params), package="engine_sim_node",
        env=dict(secret))]
    ref = dict(profile=profile, cycles=int(cycles),
               preview=spec.preview if preview is None else int(preview))
    nodes.append(NodeSpec(REFERENCE, REFERENCE, dict(ref, **(reference or {})),
                          package="engine_sim_node"))
    for c, restart in ((spec, respawn), (fallback, False)):
        if c is not None:
            nodes += controller_nodes(c, options, extra, c.command_topic if supervised
                                      else topics.COMMAND, restart)
    if supervised:
        nodes.append(NodeSpec(SUPERVISOR, SUPERVISOR, dict(
            primary=spec.name, fallback=fallback.name if fallback else "",
            primary_topics=list(spec.watch), fallback_topics=list(fallback.watch) if fallback
            else [], mode=mode, real_time_factor=rtf),
            package=SUPERVISOR_PACKAGE, env=dict(secret)))
    if bag is not None:
        want = list(record) if record is not None else recorded_topics(spec, fallback,
                                                                         supervised)
        # respawned when it dies: the new one continues the bag (the graph's recording
        # session) and the lockstep plant waits for it (recorder_wait_s)
        nodes.append(NodeSpec(RECORDER, RECORDER, dict(output=str(bag), topics=want),
                              package=TOOLS_PACKAGE, respawn=True,
                              respawn_delay=RECORDER_RESPAWN_DELAY_S))
    if live is not None:
        nodes.append(NodeSpec(LIVE, LIVE, dict(live), package="live_bridge_node"))
    return _graph(spec, nodes, extra)


def fallback_of(spec: ControllerSpec, supervised: bool = True) -> ControllerSpec | None:
    """The live fallback beside `spec` (the benchmark ECU; none for the ECU itself, or
    unsupervised)."""
    return controller(FALLBACK) if supervised and spec.name != FALLBACK else None


def plant_roles(spec: ControllerSpec, fallback: ControllerSpec | None, supervised: bool = True,
                recorded: bool = True) -> list[str]:
    """The lockstep roles the plant waits for: the reference, the controller's and its
    fallback's nodes, the supervisor and the recorder."""
    return ["reference"] + spec.roles + (fallback.roles if fallback else []) + \
        (["supervisor"] if supervised else []) + (["recorder"] if recorded else [])


def launch_fragment(name: str) -> str:
    """The launch file of a controller's own nodes, which its package ships:
    share/<package>/launch/<name>.launch.yaml (closed_loop.launch.yaml includes it)."""
    return str(package_share(controller(name).package) / "launch" / f"{name}.launch.yaml")


def for_launch(name: str) -> dict:
    """What closed_loop.launch.yaml needs to know of controller `name`, from its spec, so that
    the file names no controller: its fragment and its fallback's, the roles the plant waits
    for, its reference preview, the supervisor's watch and what the bag records (the same as
    closed_loop_graph's, supervised and recorded)."""
    spec = controller(name)
    fallback = fallback_of(spec)
    return {"fragment": launch_fragment(spec.name),
            "fallback": fallback.name if fallback else "",
            "fallback_fragment": launch_fragment(fallback.name) if fallback else "",
            "roles": plant_roles(spec, fallback),
            "preview": spec.preview,
            "primary_topics": list(spec.watch),
            "fallback_topics": list(fallback.watch) if fallback else [],
            "recorded": recorded_topics(spec, fallback)}


def live_port_problem(host: str, port: int) -> str:
    """Why the live view cannot serve on host:port ('' if it can): checked before any run
    starts, so a busy port is one line, not a failed run."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            return (f"cannot serve on {host}:{port}: {exc.strerror} (another program, or another "
                    "live view, holds it: give another with --live-port N)")
    return ""


def _checked_options(spec: ControllerSpec, options: dict | None, known: list[str]) -> dict:
    options = dict(options or {})
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise ValueError(f"controller '{spec.name}' takes no option(s) {', '.join(unknown)} "
                         f"(its graph's options: {', '.join(known) or 'none'})")
    return options


def _graph(spec: ControllerSpec, nodes: list[NodeSpec], extra: dict) -> LoopGraph:
    """The graph, with the remaining per-node parameters applied; none may be left over."""
    for n in nodes:
        n.params.update(extra.pop(n.name, {}))
    if extra:
        raise ValueError(f"node_params for nodes not in the graph: {', '.join(extra)}")
    return LoopGraph(spec, nodes)


def controller_nodes(c: ControllerSpec, options: dict, extra: dict, target: str,
                     respawn: bool = False) -> list[NodeSpec]:
    """The processes of one controller, its command published on `target`; `extra` (by node
    name) parameters are taken out of the dict."""
    out = []
    for n in c.nodes:
        params = n.params(options)
        own = n.command_topic or c.command_topic
        remaps = {own: target} if n.role == "controller" and own != target else {}
        out.append(NodeSpec(n.name, n.executable, dict(params, **extra.pop(n.name, {})),
                            remaps=remaps, package=c.package, respawn=respawn))
    return out


def replay_graph(ctrl: ControllerSpec | str, bag: str, out_bag: str, *, cycles: int = 0,
                 options: dict | None = None, node_params: dict | None = None) -> LoopGraph:
    """The controller's part of the closed-loop graph fed by a recorded run (`engine-mpc
    replay`): the bag replayer in place of the plant and the reference player, the controller's
    nodes (its estimator too) on their own command topic, and a recorder of what they answer
    into `out_bag`. The replayer feeds one recorded cycle at a time, in lockstep."""
    spec = controller(ctrl) if isinstance(ctrl, str) else ctrl
    options = _checked_options(spec, options, spec.options)
    extra = dict(node_params or {})
    nodes = [NodeSpec(REPLAYER, REPLAYER, dict(
        bag=str(bag), controller=spec.name, preview=spec.preview, cycles=int(cycles),
        expected_roles=spec.roles + ["recorder"]), package=TOOLS_PACKAGE)]
    nodes += controller_nodes(spec, options, extra, spec.command_topic)
    want = [topics.MEASUREMENT, topics.REFERENCE, spec.command_topic, spec.status_topic,
            *spec.watch_topics, topics.RUN_STATUS]
    nodes.append(NodeSpec(RECORDER, RECORDER, dict(output=str(out_bag), topics=want,
                                                   final_topic=spec.status_topic),
                          package=TOOLS_PACKAGE))
    return _graph(spec, nodes, extra)


def graph_options(spec: ControllerSpec, supervised: bool = True) -> list[str]:
    """The options of a controller's graph: its own, and its fallback's."""
    if not supervised or spec.name == FALLBACK:
        return spec.options
    return list(dict.fromkeys(spec.options + controller(FALLBACK).options))


def recorded_topics(spec: ControllerSpec, fallback: ControllerSpec | None,
                    supervised: bool = True) -> list[str]:
    """What a closed-loop bag holds: RECORDED and the controller's status; supervised, also the
    supervisor's status and each controller's own command (and the fallback's status)."""
    want = list(RECORDED) + [spec.status_topic]
    if supervised:
        want += [topics.SUPERVISOR_STATUS, spec.command_topic]
    if fallback is not None:
        want += [fallback.status_topic, fallback.command_topic]
    return want
