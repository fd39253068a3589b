"""The closed-loop graph, composed once: plant, reference player, one controller (with its
estimator where it has one), and a bag recorder and/or in-process monitors.

`engine-mpc run`, `collect-imitation`, `demo`, the ECU and imitation evaluators and the
integration tests all build their graph here; `closed_loop.launch.yaml` (package engine_mpc)
describes the same graph, and a test holds the two equal. Controllers are plug-ins: each package
registers a `ControllerSpec` in the entry-point group `engine-mpc.controllers`, so this module
names none of them (docs/design.md, "Adding a controller").
"""
from __future__ import annotations

from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Callable

from . import topics
from .procgraph import NodeSpec, resolve_executable

GROUP = "engine-mpc.controllers"
PLANT = "engine_sim_node"
REFERENCE = "reference_node"
RECORDER = "bag_recorder"
# what every closed-loop bag holds besides the controller's own status
RECORDED = (topics.MEASUREMENT, topics.REFERENCE, topics.COMMAND, topics.RUN_STATUS,
            topics.CLOCK, topics.READY)


@dataclass(frozen=True)
class ControllerNode:
    """One process of a controller. `options` are the graph options (artifact, policy,
    maps_file, ...) passed to it as parameters of the same name."""

    name: str
    executable: str
    role: str = "controller"
    options: tuple[str, ...] = ()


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

    @property
    def status_topic(self) -> str:
        return topics.controller_status(self.name)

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
                      plant: dict | None = None, node_params: dict | None = None) -> LoopGraph:
    """The graph of one closed-loop run.

    start: (speed_rpm, fq_mg, soi_cad_atdc, vgt_pct), the plant's initial steady state.
    bag: record into this folder (bag_recorder, `record` topics: default RECORDED and the
    controller's status); monitors: names of in-process lockstep monitors (role `monitor`) the
    plant also waits for; options: artifact / policy / maps_file ... for the controller's nodes
    ('' or absent: their committed default); preview: the reference preview (default: the
    controller's); reference / plant / node_params: extra parameters (node_params by node name).
    """
    spec = controller(ctrl) if isinstance(ctrl, str) else ctrl
    options = dict(options or {})
    unknown = sorted(set(options) - set(spec.options))
    if unknown:
        raise ValueError(f"controller '{spec.name}' takes no option(s) {', '.join(unknown)} "
                         f"(its options: {', '.join(spec.options) or 'none'})")
    speed, fq, soi, vgt = (float(v) for v in start)
    roles = ["reference"] + spec.roles + (["recorder"] if bag is not None else []) + \
        ["monitor"] * len(monitors)
    extra = dict(node_params or {})
    nodes = [NodeSpec(PLANT, PLANT, dict(
        expected_roles=roles, command_source=spec.name, initial_fq_mg=fq,
        initial_soi_cad_atdc=soi, initial_vgt_pct=vgt, initial_speed_rpm=speed,
        **(plant or {})), package="engine_sim_node")]
    ref = dict(profile=profile, cycles=int(cycles),
               preview=spec.preview if preview is None else int(preview))
    nodes.append(NodeSpec(REFERENCE, REFERENCE, dict(ref, **(reference or {})),
                          package="engine_sim_node"))
    for n in spec.nodes:
        params = {o: options.get(o, "") for o in n.options}
        nodes.append(NodeSpec(n.name, n.executable, dict(params, **extra.pop(n.name, {})),
                              package=spec.package))
    if bag is not None:
        want = list(record) if record is not None else list(RECORDED) + [spec.status_topic]
        nodes.append(NodeSpec(RECORDER, RECORDER, dict(output=str(bag), topics=want),
                              package="engine_common"))
    for n in nodes:
        n.params.update(extra.pop(n.name, {}))
    if extra:
        raise ValueError(f"node_params for nodes not in the graph: {', '.join(extra)}")
    return LoopGraph(spec, nodes)
