"""Two hosts on one machine: two Linux network namespaces joined by a veth pair, each with its
own loopback and address, multicast routed over the link (DDS discovery needs it). What runs in
one namespace reaches the other only across the link, as between two machines on one switch;
the graph's nodes are started in either with `prefix(side)` before their command. Needs root
(or CAP_NET_ADMIN) and iproute2; `unavailable()` says why not, for a test to skip with.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from contextlib import contextmanager
from pathlib import Path

from .procgraph import ProcessGraph, isolated_env


class LinkError(RuntimeError):
    pass


def _ip(*args: str) -> str:
    r = subprocess.run(["ip", *args], capture_output=True, text=True)
    if r.returncode != 0:
        raise LinkError(f"ip {' '.join(args)}: {r.stderr.strip() or r.returncode}")
    return r.stdout


def _ip_tc(ns: str, *args: str) -> None:
    r = subprocess.run(["ip", "netns", "exec", ns, "tc", *args], capture_output=True, text=True)
    if r.returncode != 0:
        raise LinkError(f"tc {' '.join(args)}: {r.stderr.strip() or r.returncode}")


def loss_unavailable() -> str:
    """Why `Link.drop_randomly` cannot run here ('' when it can)."""
    if shutil.which("nft") is None:
        return "nftables ('nft') is not installed (Debian: apt-get install nftables)"
    return ""


@contextmanager
def _scratch_namespace(prefix: str):
    """A namespace that lives for one probe only (LinkError: none can be made)."""
    name = f"{prefix}{os.getpid() % 100000}"
    _ip("netns", "add", name)
    try:
        yield name
    finally:
        subprocess.run(["ip", "netns", "del", name], capture_output=True)


def delay_unavailable() -> str:
    """Why `Link.delay` cannot run here ('' when it can): it needs the kernel's netem."""
    if shutil.which("tc") is None:
        return "iproute2's 'tc' is not installed"
    try:
        with _scratch_namespace("emtc") as name:
            try:
                _ip("-n", name, "link", "set", "lo", "up")
                _ip_tc(name, "qdisc", "add", "dev", "lo", "root", "netem", "delay", "1ms")
            except LinkError as exc:
                return f"this kernel has no netem ({exc})"
    except LinkError as exc:
        return f"network namespaces cannot be made here ({exc})"
    return ""


def unavailable() -> str:
    """Why two namespaces cannot be made here ('' when they can)."""
    if shutil.which("ip") is None:
        return "iproute2 ('ip') is not installed"
    if os.geteuid() != 0:
        return "network namespaces need root (or CAP_NET_ADMIN)"
    try:
        with _scratch_namespace("emck"):
            pass
    except LinkError as exc:
        return f"network namespaces cannot be made here ({exc})"
    return ""


class Link:
    """Namespaces `<tag>a` and `<tag>b`, addresses 10.231.N.1 and .2 on one /24."""

    def __init__(self, tag: str = "", subnet: int | None = None):
        tag = tag or f"em{os.getpid() % 10000}"
        self.ns = {"a": f"{tag}a", "b": f"{tag}b"}
        self.dev = {"a": f"{tag}a0", "b": f"{tag}b0"}   # interface names: 15 characters at most
        n = os.getpid() % 250 + 1 if subnet is None else subnet
        self.addr = {"a": f"10.231.{n}.1", "b": f"10.231.{n}.2"}
        self._made: list[str] = []      # namespaces this object created (and alone deletes)
        self._veth = False              # the pair still in the root namespace

    def __enter__(self) -> "Link":
        try:
            for side in "ab":
                _ip("netns", "add", self.ns[side])
                self._made.append(self.ns[side])
            _ip("link", "add", self.dev["a"], "type", "veth", "peer", "name", self.dev["b"])
            self._veth = True
            for side in "ab":
                ns, dev = self.ns[side], self.dev[side]
                _ip("link", "set", dev, "netns", ns)
                self._veth = side == "a"    # b's end is still here until it moves too
                _ip("-n", ns, "addr", "add", f"{self.addr[side]}/24", "dev", dev)
                _ip("-n", ns, "link", "set", "lo", "up")
                _ip("-n", ns, "link", "set", dev, "up")
                _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)
        except LinkError:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._veth:      # a pair not (wholly) moved yet: deleting one end deletes both
            subprocess.run(["ip", "link", "del", self.dev["a"]], capture_output=True)
            subprocess.run(["ip", "link", "del", self.dev["b"]], capture_output=True)
            self._veth = False
        for ns in self._made:   # a moved pair goes with its namespaces
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        self._made = []

    def prefix(self, side: str) -> list[str]:
        """The command prefix that runs a process on host `side` ('a' or 'b')."""
        return ["ip", "netns", "exec", self.ns[side]]

    def set_up(self, up: bool) -> None:
        """Take the link down (as a pulled cable: both ends lose carrier) or bring it back up.
        The kernel drops a device's routes when it goes down: the multicast route comes back
        with it, or discovery would stay cut."""
        _ip("-n", self.ns["a"], "link", "set", self.dev["a"], "up" if up else "down")
        if up:
            for side in "ab":
                _ip("-n", self.ns[side], "route", "replace", "224.0.0.0/4", "dev", self.dev[side])

    def remove_host(self, side: str) -> None:
        """Host `side` leaves the network for good: its namespace is deleted and the link with
        it (what still runs there keeps running, cut off, until it is stopped)."""
        _ip("-n", self.ns[side], "link", "del", self.dev[side])
        _ip("netns", "del", self.ns[side])
        self._made.remove(self.ns[side])

    def drop_randomly(self, percent: int) -> None:
        """Drop `percent` % of the packets that arrive over the link, on either host, at random
        (nftables; what is dropped is counted: `dropped()`). Traffic within a host is untouched."""
        if not 0 < percent < 100:
            raise ValueError(f"a loss of {percent} %: give 1..99")
        for side in "ab":
            rules = ("table inet engine_mpc_loss {\n counter dropped {}\n chain input {\n"
                     "  type filter hook input priority 0; policy accept;\n"
                     f'  iifname "{self.dev[side]}" numgen random mod 100 < {percent} '
                     "counter name dropped drop\n }\n}\n")
            r = subprocess.run(self.prefix(side) + ["nft", "-f", "-"], input=rules, text=True,
                               capture_output=True)
            if r.returncode != 0:
                raise LinkError(f"nft on host {side}: {r.stderr.strip() or r.returncode}")

    def dropped(self) -> dict[str, int]:
        """Packets the loss rules dropped on each host so far."""
        out = {}
        for side in "ab":
            r = subprocess.run(self.prefix(side) + ["nft", "-j", "list", "counter", "inet",
                                                    "engine_mpc_loss", "dropped"],
                               capture_output=True, text=True)
            if r.returncode != 0:
                raise LinkError(f"nft on host {side}: {r.stderr.strip() or r.returncode}")
            out[side] = next(o["counter"]["packets"] for o in json.loads(r.stdout)["nftables"]
                             if "counter" in o)
        return out

    def delay(self, ms: float) -> None:
        """Delay every packet leaving either host over the link by `ms` (netem)."""
        for side in "ab":
            _ip_tc(self.ns[side], "qdisc", "add", "dev", self.dev[side], "root", "netem",
                   "delay", f"{ms}ms")

    def bytes_received(self, side: str) -> int:
        """Bytes that reached host `side` over the link."""
        out = _ip("-n", self.ns[side], "-s", "-j", "link", "show", self.dev[side])
        return int(json.loads(out)[0]["stats64"]["rx"]["bytes"])


def run_split(link: Link, nodes: list, on_b: set[str], domain_id: int, log_dir=None,
              plant: str = "engine_sim_node", timeout_s: float = 300.0,
              during=None) -> dict[str, int | None]:
    """Run one graph across the two hosts: the nodes named in `on_b` on host b, the others on
    host a, discovery over the link (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET); until `plant`
    exits. `during(graphs, env)`, if given, is called once both hosts' graphs have started
    (graphs: ProcessGraph by side; env: the graph's environment), in this thread. Returns
    every node's exit code."""
    env = dict(isolated_env(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
    side = {"a": [n for n in nodes if n.name not in on_b], "b": [n for n in nodes if n.name in on_b]}
    missing = on_b - {n.name for n in side["b"]}
    if missing:
        raise ValueError(f"no node(s) {', '.join(sorted(missing))} in the graph")
    graphs = {s: ProcessGraph(side[s], domain_id, env=env, prefix=link.prefix(s),
                              log_dir=Path(log_dir) / s if log_dir else None) for s in "ab"}
    codes: dict[str, int | None] = {}
    try:
        graphs["b"].start()
        graphs["a"].start()
        if during is not None:
            during(graphs, env)
        deadline = time.monotonic() + timeout_s
        while graphs["a"].procs[plant].poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
    finally:
        # host a first: its recorder keeps the plant's last words; then host b
        for s in "ab":
            codes.update(graphs[s].stop())
    return codes
