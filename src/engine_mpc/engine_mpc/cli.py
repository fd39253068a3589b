"""`engine-mpc`: one umbrella command for the project's tools, each a subcommand.

The umbrella names no package: every package registers its own subcommands in the entry-point
group `engine-mpc.commands` (`name = module:function`, as ros2cli's verbs register in
`ros2cli.command`). A command's module is imported only when it runs, or for `--help`; one
that fails to import is listed as unavailable and does not break the others.
"""
from __future__ import annotations

import inspect
import sys
from importlib.metadata import EntryPoint, entry_points

from engine_common import exitguard

GROUP = "engine-mpc.commands"


def commands(group: str = GROUP) -> dict[str, EntryPoint]:
    """Registered subcommands by name (the function takes argv, a list of str, returns an int)."""
    found: dict[str, EntryPoint] = {}
    for ep in entry_points(group=group):
        found.setdefault(ep.name, ep)   # the first installed distribution wins, as pip orders them
    return dict(sorted(found.items()))


def summary(ep: EntryPoint) -> str:
    """One line of help: the function's docstring, else its module's, without the command name."""
    try:
        func = ep.load()
    except Exception as exc:   # a broken package must not hide the other commands
        return f"(unavailable: {type(exc).__name__}: {exc})"
    doc = inspect.getdoc(func) or inspect.getdoc(sys.modules.get(func.__module__)) or ""
    line = doc.strip().splitlines()[0] if doc.strip() else ""
    if line.startswith("`") and "`:" in line:
        line = line.split("`:", 1)[1].strip()
    return line


def usage(prog: str, table: dict[str, EntryPoint], what: str = "COMMAND") -> str:
    width = max((len(n) for n in table), default=0)
    lines = [f"usage: {prog} {what} [args...]", "", f"{what.lower()}s:"]
    lines += [f"  {n:<{width}}  {summary(ep)}" for n, ep in table.items()]
    lines += ["", f"{prog} {what} --help shows the options of one {what.lower()}."]
    return "\n".join(lines)


def dispatch(prog: str, group: str, argv: list[str], what: str = "COMMAND") -> int:
    table = commands(group)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage(prog, table, what))
        return 0
    name, rest = argv[0], argv[1:]
    if name not in table:
        known = ", ".join(table) or "none installed"
        print(f"{prog}: unknown {what.lower()} '{name}' (known: {known})\n\n"
              f"{usage(prog, table, what)}", file=sys.stderr)
        return 2
    return int(table[name].load()(rest) or 0)


def main(argv: list[str] | None = None) -> int:
    try:
        rc = dispatch("engine-mpc", GROUP, list(sys.argv[1:] if argv is None else argv))
    except BaseException:
        exitguard.close_all(1)
        raise
    # the command's own participants (a launcher's watch) go now, with its exit code should
    # their teardown hang (engine_common.exitguard)
    exitguard.close_all(rc)
    if argv is None:
        # the command's own process (its entry script): leave without the interpreter's
        # teardown of every loaded module, its participants closed above
        exitguard.leave(rc)
    return rc


if __name__ == "__main__":
    sys.exit(main())
