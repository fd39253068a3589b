"""Package layering, checked by reading the sources (ast only: nothing of the project is imported).

What a user relies on: a lower package never imports a higher one, so installing or testing a
lower package never drags in a higher one. Concretely:

- every reference from one project package to another (an import anywhere in a file, a lazy
  "pkg.mod" / "pkg.mod:func" string, a setup.py entry point) is declared in its package.xml;
- neither the declared nor the actual dependency graph between project packages has a cycle;
- engine_common is the ground layer: it references no other project package, and its
  package.xml and setup.py declare exactly the third-party modules it imports.

The project packages are discovered: every src/<pkg>/ with both package.xml and setup.py (the
CMake message package engine_interfaces has no setup.py and is not one of them).
"""
from __future__ import annotations

import ast
import functools
import re
import sys
import xml.etree.ElementTree as ET
from collections import defaultdict, deque
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SRC = REPO / "src"
GROUND = "engine_common"

# engine_common's third-party imports: top-level module -> (package.xml key, pip distribution
# for setup.py's install_requires, or None where ROS provides it and pip does not).
THIRD_PARTY = {
    "numpy": ("python3-numpy", "numpy"),
    "yaml": ("python3-yaml", "PyYAML"),
    "mcap": ("python3-mcap", "mcap"),
    "mcap_ros2": ("python3-mcap-ros2-support", "mcap-ros2-support"),
    "matplotlib": ("python3-matplotlib", "matplotlib"),
    "tqdm": ("python3-tqdm", "tqdm"),
    "rclpy": ("rclpy", None),
    "rcl_interfaces": ("rcl_interfaces", None),
    "rosgraph_msgs": ("rosgraph_msgs", None),
    "diagnostic_msgs": ("diagnostic_msgs", None),
    "std_msgs": ("std_msgs", None),
    "builtin_interfaces": ("builtin_interfaces", None),
    "engine_interfaces": ("engine_interfaces", None),
}
# ament_python convention: setup.py's install_requires may also name setuptools.
ALLOWED_EXTRA_REQUIRES = {"setuptools"}

# "pkg.mod", "pkg.mod:func": a dotted module path, optionally with an attribute after ':'.
MODULE_STRING = re.compile(r"^([a-z_][a-z0-9_]*)(\.[a-z_][a-z0-9_]*)*(:[A-Za-z_][A-Za-z0-9_.]*)?$")
IMPORT_FUNCTIONS = {"import_module", "__import__"}
# "nmpc_node.yaml" is a file name, not a module.
FILE_SUFFIXES = {"py", "yaml", "yml", "json", "csv", "npz", "md", "txt", "xml", "so", "mcap", "db3"}


@dataclass(frozen=True)
class Ref:
    """One reference to a module: where it is and what it says."""
    file: Path      # relative to the repository root
    line: int
    module: str     # dotted module name ("engine_sim_node.reference")
    text: str       # the construct, for the message ("from x import y", "'x.y:f'")
    kind: str = "import"    # "import" statement, "lazy" string / import_module, "entry point"

    @property
    def top(self) -> str:
        return self.module.split(".")[0]

    def where(self) -> str:
        return f"{self.file}:{self.line}: {self.text}"


# ---------------------------------------------------------------------------------- analyser

def module_refs(tree: ast.AST, file: Path, projects: set[str]) -> list[Ref]:
    """Every absolute import in the tree (any module) and every lazy reference to a project
    package: a "pkg.mod[:func]" string constant or a literal import_module/__import__ argument.

    The whole tree is walked, so imports in functions, methods, `if TYPE_CHECKING:` blocks and
    try/except count; relative imports name the file's own package and are skipped.
    """
    refs: list[Ref] = []
    import_call_args: set[int] = set()      # ast.walk visits a call before its argument
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            refs += [Ref(file, node.lineno, a.name, f"import {a.name}") for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = ", ".join(a.name for a in node.names)
            refs.append(Ref(file, node.lineno, node.module, f"from {node.module} import {names}"))
        elif isinstance(node, ast.Call) and _is_import_call(node) and node.args \
                and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            arg = node.args[0]
            import_call_args.add(id(arg))
            refs.append(Ref(file, node.lineno, arg.value, f"{_call_name(node)}({arg.value!r})",
                            "lazy"))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and id(node) not in import_call_args:
            module = project_module_string(node.value, projects)
            if module:
                refs.append(Ref(file, node.lineno, module, repr(node.value), "lazy"))
    return refs


def project_module_string(s: str, projects: set[str]) -> str | None:
    """The module named by a "pkg.mod" or "pkg.mod:func" string whose pkg is a project package.
    A bare name ("nmpc_node", an executable or node name) is not an import."""
    if not ("." in s or ":" in s) or not MODULE_STRING.match(s):
        return None
    module = s.split(":")[0]
    if module.split(".")[0] not in projects or module.rsplit(".", 1)[-1] in FILE_SUFFIXES:
        return None
    return module


def _call_name(call: ast.Call) -> str:
    f = call.func
    return f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")


def _is_import_call(call: ast.Call) -> bool:
    return _call_name(call) in IMPORT_FUNCTIONS


def setup_keywords(path: Path) -> dict[str, ast.expr]:
    """The keyword arguments of setup.py's `setup(...)` call (parsed, never executed)."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Call) and _call_name(node) == "setup":
            return {k.arg: k.value for k in node.keywords if k.arg}
    raise AssertionError(f"{path.relative_to(REPO)}: no setup(...) call")


def entry_point_refs(path: Path) -> list[Ref]:
    """setup.py's entry points ("name = pkg.mod:func"): each is a reference of that package."""
    node = setup_keywords(path).get("entry_points")
    if node is None:
        return []
    values = node.values if isinstance(node, ast.Dict) else [node]   # group names are not refs
    refs = []
    for value in values:
        for c in ast.walk(value):
            if isinstance(c, ast.Constant) and isinstance(c.value, str):
                for spec in c.value.splitlines():          # also the ini-style string form
                    if "=" in spec:
                        target = spec.split("=", 1)[1].strip()
                        refs.append(Ref(path.relative_to(REPO), c.lineno,
                                        target.split(":")[0], f"entry point {spec.strip()!r}",
                                        "entry point"))
    return refs


# ---------------------------------------------------------------------------------- the tree

@dataclass
class Package:
    name: str
    xml: dict[str, set[str]]      # package.xml tag -> names ("exec_depend" -> {"rclpy", ...})
    refs: list[Ref]               # every module reference of its .py files and entry points

    def declared(self, projects: set[str]) -> set[str]:
        """Project packages named in exec_depend, depend or build_depend."""
        tags = ("exec_depend", "depend", "build_depend")
        return set().union(*(self.xml.get(t, set()) for t in tags)) & projects - {self.name}


def read_package_xml(path: Path) -> dict[str, set[str]]:
    deps: dict[str, set[str]] = defaultdict(set)
    for el in ET.parse(path).getroot():
        if el.tag.endswith("depend") and el.text:
            deps[el.tag].add(el.text.strip())
    return deps


@functools.lru_cache(maxsize=None)
def packages() -> dict[str, Package]:
    """The project's Python packages, each with its package.xml and all its references."""
    names = sorted(p.parent.name for p in SRC.glob("*/package.xml")
                   if (p.parent / "setup.py").is_file())
    projects = set(names)
    out = {}
    for name in names:
        root = SRC / name
        refs = entry_point_refs(root / "setup.py")
        for py in sorted((root / name).rglob("*.py")):
            tree = ast.parse(py.read_text(), str(py))
            refs += module_refs(tree, py.relative_to(REPO), projects)
        out[name] = Package(name, read_package_xml(root / "package.xml"), refs)
    return out


def project_names() -> set[str]:
    return set(packages())


def cross_refs(pkg: Package) -> list[Ref]:
    """pkg's references to other project packages."""
    return [r for r in pkg.refs if r.top in project_names() and r.top != pkg.name]


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One shortest cycle per strongly connected component of more than one node
    (each as [a, b, ..., a])."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    components: list[set[str]] = []

    def connect(v: str) -> None:                     # Tarjan; the graph has a handful of nodes
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                component.add(w)
                if w == v:
                    break
            components.append(component)

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return [_shortest_cycle(graph, min(c), c) for c in components if len(c) > 1]


def _shortest_cycle(graph: dict[str, set[str]], start: str, within: set[str]) -> list[str]:
    parent: dict[str, str] = {}
    queue = deque([start])
    while queue:
        v = queue.popleft()
        for w in sorted(graph.get(v, ())):
            if w == start:
                path = [v]
                while path[-1] != start:
                    path.append(parent[path[-1]])
                return path[::-1] + [start]
            if w in within and w not in parent:
                parent[w] = v
                queue.append(w)
    raise AssertionError(f"no cycle through {start}")


def report(title: str, lines: list[str]) -> str:
    return f"{title} ({len(lines)}):\n  " + "\n  ".join(lines)


# ---------------------------------------------------------------------------------- the tests

def test_analyser_finds_imports_in_functions_from_imports_and_strings():
    """The analyser itself: if it found nothing, every layering test would pass vacuously."""
    source = (
        "import os\n"
        "from .sibling import x\n"
        "def f():\n"
        "    import beta.core\n"
        "from gamma.sub import thing\n"
        "TABLE = {'run': 'alpha.cli:main', 'node': 'alpha', 'file': 'beta.yaml'}\n"
        "def g():\n"
        "    return importlib.import_module('gamma')\n"
    )
    refs = module_refs(ast.parse(source), Path("x.py"), {"alpha", "beta", "gamma"})
    found = {(r.line, r.module) for r in refs}
    assert {(1, "os"), (4, "beta.core"), (5, "gamma.sub"), (6, "alpha.cli"), (8, "gamma")} <= found
    assert not any(r.module in ("alpha", "beta.yaml") for r in refs), "name or file, not import"
    assert not any(r.module.startswith("sibling") for r in refs), "relative imports are skipped"


def test_discovery_finds_the_packages_and_their_imports():
    """Discovery is not silently empty: the packages and a few hundred references are there."""
    pkgs = packages()
    assert len(pkgs) >= 5, sorted(pkgs)
    assert GROUND in pkgs and "engine_interfaces" not in pkgs
    assert sum(len(p.refs) for p in pkgs.values()) >= 300
    assert sum(len(cross_refs(p)) for p in pkgs.values()) >= 20


def test_every_cross_package_reference_is_declared():
    """A package imports another project package only if its package.xml depends on it."""
    bad = [f"{r.where()}  ({name} -> {r.top}: not in {name}/package.xml)"
           for name, pkg in packages().items()
           for r in cross_refs(pkg) if r.top not in pkg.declared(project_names())]
    assert not bad, report("upward or undeclared imports", bad)


def test_declared_dependency_graph_has_no_cycle():
    """The package.xml dependencies between project packages form layers, not a loop."""
    graph = {n: p.declared(project_names()) for n, p in packages().items()}
    cycles = find_cycles(graph)
    assert not cycles, report("cycles among package.xml dependencies",
                              [" -> ".join(c) for c in cycles])


def test_reference_graph_has_no_cycle():
    """What the code actually references between project packages has no loop either."""
    first_ref: dict[tuple[str, str], Ref] = {}
    for name, pkg in packages().items():
        for r in cross_refs(pkg):
            first_ref.setdefault((name, r.top), r)
    graph: dict[str, set[str]] = defaultdict(set)
    for a, b in first_ref:
        graph[a].add(b)
    lines = []
    for cycle in find_cycles(graph):
        edges = [f"{a} -> {b}  at {first_ref[a, b].where()}" for a, b in zip(cycle, cycle[1:])]
        lines.append(" -> ".join(cycle) + "\n    " + "\n    ".join(edges))
    assert not lines, report("cycles among actual references", lines)


def test_engine_common_is_the_ground_layer():
    """engine_common references no other project package (engine_interfaces, the message
    package, is not a Python project package and is allowed)."""
    bad = [r.where() for r in cross_refs(packages()[GROUND])]
    assert not bad, report(f"{GROUND} references higher packages", bad)


def _ground_third_party_imports() -> dict[str, Ref]:
    """engine_common's absolute imports of non-stdlib, non-project top-level modules."""
    skip = set(sys.stdlib_module_names) | {"__future__"} | project_names()
    out: dict[str, Ref] = {}
    for r in packages()[GROUND].refs:
        if r.kind == "import" and r.top not in skip:
            out.setdefault(r.top, r)
    unknown = [f"{r.where()}  ({m}: add it to the table and to package.xml)"
               for m, r in sorted(out.items()) if m not in THIRD_PARTY]
    assert not unknown, report("imports missing from the THIRD_PARTY table", unknown)
    return out


def test_engine_common_package_xml_lists_exactly_what_it_imports():
    """engine_common's package.xml exec dependencies are exactly its third-party imports."""
    imports = _ground_third_party_imports()
    xml = packages()[GROUND].xml
    declared = xml.get("exec_depend", set()) | xml.get("depend", set())
    declared -= xml.get("test_depend", set())
    wanted = {THIRD_PARTY[m][0]: r for m, r in imports.items()}
    missing = [f"{r.where()}  (needs <exec_depend>{key}</exec_depend>)"
               for key, r in sorted(wanted.items()) if key not in declared]
    extra = [f"src/{GROUND}/package.xml: {key} (nothing imports it)"
             for key in sorted(declared - set(wanted))]
    assert not missing + extra, report(f"{GROUND}/package.xml differs from its imports",
                                       missing + extra)


def _requirement_name(spec: str) -> str:
    name = re.split(r"[\s<>=!~;\[(@]", spec.strip(), maxsplit=1)[0]
    return re.sub(r"[-_.]+", "-", name).lower()


def test_engine_common_install_requires_lists_exactly_its_pip_imports():
    """engine_common's setup.py install_requires names exactly the pip distributions it
    imports (ROS packages come from ament, not pip; setuptools may stay)."""
    imports = _ground_third_party_imports()
    setup_py = SRC / GROUND / "setup.py"
    node = setup_keywords(setup_py).get("install_requires")
    listed = {_requirement_name(s) for s in (ast.literal_eval(node) if node is not None else [])}
    wanted = {_requirement_name(THIRD_PARTY[m][1]): r
              for m, r in imports.items() if THIRD_PARTY[m][1]}
    missing = [f"{r.where()}  (install_requires needs {THIRD_PARTY[r.top][1]!r})"
               for name, r in sorted(wanted.items()) if name not in listed]
    extra = [f"src/{GROUND}/setup.py: install_requires {name!r} (nothing imports it)"
             for name in sorted(listed - set(wanted) - ALLOWED_EXTRA_REQUIRES)]
    assert not missing + extra, report(
        f"{GROUND}/setup.py install_requires differs from its imports", missing + extra)


# ---------------------------------------------------------------------------------- modules

def module_names(pkg_root: Path) -> dict[str, Path]:
    """Every module of a package folder (src/<pkg>/<pkg>): dotted name -> file."""
    out = {}
    for py in sorted(pkg_root.rglob("*.py")):
        parts = py.relative_to(pkg_root.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = py
    return out


def import_edges(tree: ast.AST, name: str, is_package: bool, modules: set[str],
                 projects: set[str]) -> set[str]:
    """The project modules that module `name` references, wherever the reference is: an
    import at the top, in a function, under `if TYPE_CHECKING:` or in a try (all the same), a
    relative import resolved, `from pkg import sub` as the submodule, a lazy "pkg.mod[:f]"
    string or import_module call."""
    def owner(dotted: str) -> str | None:
        while dotted and dotted not in modules:
            dotted = dotted.rpartition(".")[0]
        return dotted or None

    here = name if is_package else name.rpartition(".")[0]
    targets: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = here.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for a in node.names:
                sub = f"{mod}.{a.name}"
                targets.add(sub if sub in modules else mod)
    refs = module_refs(tree, Path(name), projects)
    targets |= {r.module for r in refs}
    return {t for t in (owner(t) for t in targets) if t and t != name}


@functools.lru_cache(maxsize=None)
def module_graph() -> dict[str, set[str]]:
    projects = project_names()
    files: dict[str, Path] = {}
    for name in projects:
        files.update(module_names(SRC / name / name))
    graph = {}
    for name, py in files.items():
        tree = ast.parse(py.read_text(), str(py))
        graph[name] = import_edges(tree, name, py.name == "__init__.py", set(files), projects)
    return graph


def test_the_module_analyser_sees_function_local_relative_and_type_checking_imports():
    modules = {"p", "p.a", "p.b", "p.c", "p.sub", "p.sub.d", "q.x"}
    source = ("from typing import TYPE_CHECKING\n"
              "from . import b\n"
              "from .sub import d\n"
              "if TYPE_CHECKING:\n"
              "    from .c import Thing\n"
              "def f():\n"
              "    from q.x import y\n"
              "LAZY = 'p.sub.d:main'\n")
    edges = import_edges(ast.parse(source), "p.a", False, modules, {"p", "q"})
    assert edges == {"p.b", "p.c", "p.sub.d", "q.x"}
    # in a package's __init__, "." is the package itself
    assert import_edges(ast.parse("from .a import x\n"), "p.sub", True, modules | {"p.sub.a"},
                        {"p"}) == {"p.sub.a"}
    assert find_cycles({"p.a": {"p.b"}, "p.b": {"p.a"}}) == [["p.a", "p.b", "p.a"]]


def test_no_module_imports_itself_round_a_cycle():
    """Between the modules of every package, no import cycle: one module's import, in a
    function or not, never leads back to it. A cycle is what a function-local import hides
    until the day the order of imports changes."""
    graph = module_graph()
    assert len(graph) >= 100 and sum(map(len, graph.values())) >= 300, "discovery is empty"
    cycles = find_cycles(graph)
    assert not cycles, report("import cycles between modules", [" -> ".join(c) for c in cycles])


def local_imports_without_a_reason(tree: ast.AST, lines: list[str]) -> list[int]:
    """Lines of the imports inside functions that say no reason: each run of them needs a
    comment on the line before its first, or on that line."""
    out = []
    for fn in ast.walk(tree):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        imps = sorted({n.lineno: n for n in ast.walk(fn)
                       if isinstance(n, (ast.Import, ast.ImportFrom))}.values(),
                      key=lambda n: n.lineno)
        prev_end = -10
        for n in imps:
            first_of_run = n.lineno > prev_end + 2
            prev_end = n.end_lineno
            if not first_of_run:
                continue
            above = lines[n.lineno - 2].strip() if n.lineno >= 2 else ""
            if not (above.startswith("#") or "#" in lines[n.lineno - 1]):
                out.append(n.lineno)
    return out


def test_an_import_inside_a_function_says_why_it_is_not_at_the_top():
    """Imports are at the top of a module, except where a comment says why not (an optional
    or slow dependency, a spec every command loads): the exception is visible, not a habit."""
    assert local_imports_without_a_reason(ast.parse(
        "def f():\n    import json\n    return json\n"), ["def f():", "    import json", ""]) == [2]
    assert local_imports_without_a_reason(ast.parse(
        "def f():\n    # optional\n    import torch\n"), ["def f():", "    # optional",
                                                          "    import torch"]) == []
    bad = []
    for name in project_names():
        for py in sorted((SRC / name / name).rglob("*.py")):
            text = py.read_text()
            bad += [f"{py.relative_to(REPO)}:{line}"
                    for line in local_imports_without_a_reason(ast.parse(text), text.split("\n"))]
    assert not bad, report("imports inside functions with no reason given", bad)
