"""The layout's dependency rule, checked on the source (every import statement,
including the ones inside functions):

* ``cbf_filter.core`` is ROS-free: it imports only itself and plain Python
  libraries, never rclpy, a ROS message/interface package, nor
  ``cbf_filter.planner`` / ``cbf_filter.nodes`` / ``cbf_filter.tools``;
* ``cbf_filter.planner`` imports the core only (no rclpy, no ROS messages,
  no nodes, no tools);
* ``cbf_filter.nodes`` never imports ``cbf_filter.tools``.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "cbf_filter"

#: top-level modules that are ROS (the client library, the ament index is
#: allowed: cbf_filter.core.paths uses it, guarded, to find the package share)
ROS_MODULES = ("rclpy", "rcl_interfaces", "rosidl_runtime_py", "rosidl_parser", "rosbag2_py",
               "builtin_interfaces", "launch", "launch_ros")


def _is_ros(top: str) -> bool:
    return (top in ROS_MODULES or top.endswith("_msgs") or top.endswith("_srvs")
            or top.endswith("_interfaces") or top.startswith("rosidl") or top.startswith("rcl"))


def module_name(path: Path, root: Path = PKG) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports(path: Path, root: Path = PKG) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in ``path``; a relative
    import is resolved against the module's package, and ``from X import a``
    yields both ``X`` and ``X.a`` (``a`` may be a submodule)."""
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names if a.name != "*"]
    return out


def violations(part: str, forbidden_parts: tuple[str, ...], ros: bool,
               root: Path = PKG) -> list[str]:
    bad = []
    for path in sorted((root / part).rglob("*.py")):
        for line, mod in imports(path, root):
            top = mod.split(".")[0]
            inner = mod.split(".")[1] if top == "cbf_filter" and "." in mod else None
            if (ros and _is_ros(top)) or inner in forbidden_parts:
                bad.append(f"{path.relative_to(root.parent)}:{line}: imports {mod}")
    return bad


def test_core_is_ros_free_and_imports_only_core():
    assert (PKG / "core").is_dir()
    assert violations("core", ("planner", "nodes", "tools"), ros=True) == []


def test_planner_imports_only_core():
    assert violations("planner", ("nodes", "tools"), ros=True) == []


def test_nodes_do_not_import_tools():
    assert violations("nodes", ("tools",), ros=False) == []


def test_the_package_root_holds_only_the_parts():
    modules = sorted(p.name for p in PKG.glob("*.py"))
    assert modules == ["__init__.py"], modules
    parts = sorted(p.name for p in PKG.iterdir() if p.is_dir() and p.name != "__pycache__")
    assert parts == ["core", "nodes", "planner", "tools"], parts


@pytest.mark.parametrize("src, bad", [
    ("import rclpy\n", True),
    ("def f():\n    from std_msgs.msg import String\n", True),
    ("from rcl_interfaces.msg import ParameterDescriptor\n", True),
    ("from ..nodes import convert\n", True),
    ("from cbf_filter.tools.bag import main\n", True),
    ("from cbf_filter import tools\n", True),
    ("from . import robot\nimport numpy\nfrom cbf_filter.core.obstacles.scene import Scene\n", False),
])
def test_the_checker_sees_a_forbidden_import(tmp_path, src, bad):
    """The rule above is only as good as its parser: a planted import is caught."""
    fake = tmp_path / "cbf_filter"
    (fake / "core" / "scene").mkdir(parents=True)
    (fake / "core" / "scene" / "planted.py").write_text(src.replace("from ..", "from ..."))
    found = violations("core", ("planner", "nodes", "tools"), ros=True, root=fake)
    assert bool(found) == bad, found


def test_console_scripts_name_existing_functions():
    """setup.py's entry points follow the layout (``module:function`` exists)."""
    import importlib
    import re

    setup = (PKG.parent / "setup.py").read_text()
    entries = re.findall(r"'([\w-]+) = ([\w.]+):(\w+)'", setup)
    assert {name for name, _, _ in entries} >= {"cbf-filter", "filter_node", "mock_arm",
                                                "waypoint_follower", "command_watchdog"}
    for name, module, func in entries:
        assert callable(getattr(importlib.import_module(module), func, None)), (name, module, func)


def test_no_module_is_a_wall():
    """One concept per file: no module much over 500 lines."""
    long = {str(p.relative_to(PKG.parent)): n for p in sorted(PKG.rglob("*.py"))
            if (n := len(p.read_text().splitlines())) > 550}
    assert not long, long



def _module_file(mod: str) -> Path | None:
    """The source of module or package ``mod`` (cbf_filter.a.b) in this tree."""
    base = PKG.parent.joinpath(*mod.split("."))
    for f in (base.with_suffix(".py"), base / "__init__.py"):
        if f.is_file():
            return f
    return None


def stale_imports(path: Path, root: Path = PKG) -> list[str]:
    """The ``cbf_filter`` imports of ``path`` that name no module of this tree
    (``import a.b``, ``from a.b import c``: ``a.b`` must be a module; ``c`` a
    submodule or a name the package's ``__init__`` defines)."""
    inside = root in path.parents
    package = ""
    if inside:
        name = module_name(path, root)
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    bad = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            mods, names = [a.name for a in node.names], []
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                if not inside:
                    continue
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            mods, names = [mod], [a.name for a in node.names if a.name != "*"]
        else:
            continue
        for mod in mods:
            if mod.split(".")[0] != "cbf_filter":
                continue
            f = _module_file(mod)
            if f is None:
                bad.append(f"{path.name}:{node.lineno}: {mod}")
                continue
            for n in names:
                if (f.name == "__init__.py" and _module_file(f"{mod}.{n}") is None
                        and not re.search(rf"\b{re.escape(n)}\b", f.read_text())):
                    bad.append(f"{path.name}:{node.lineno}: {mod}.{n}")
    return bad


def test_every_cbf_filter_import_is_in_this_tree():
    """A stale path (say ``cbf_filter.scene`` after the move to core/) fails here,
    even where an editable install of another checkout would still import it."""
    files = sorted(PKG.rglob("*.py")) + sorted(Path(__file__).parent.glob("*.py"))
    assert [b for f in files for b in stale_imports(f)] == []


@pytest.mark.parametrize("src", ["import cbf_filter.scene\n", "from cbf_filter import scene\n",
                                 "def f():\n    from cbf_filter.bench.runner import x\n"])
def test_a_stale_import_is_seen(tmp_path, src):
    f = tmp_path / "test_planted.py"
    f.write_text(src)
    assert stale_imports(f)


# ------------------------------------------------------------------ private names
def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def private_uses(root: Path = PKG) -> list[str]:
    """Uses of another module's private name (``_x``): imported by name
    (``from m import _x``), read off an imported module (``m._x``), or
    reached through an object (``obj._x``, ``self.part._x``: anything but a
    bare ``self`` or ``cls``) when ``_x`` is defined in another module of the
    package (:func:`private_definitions`). A name used elsewhere is an API and
    must say so by its name."""
    modules = {module_name(p, root): p for p in root.rglob("*.py")}
    trees = {name: ast.parse(p.read_text(), str(p)) for name, p in modules.items()}
    defined = {name: private_definitions(tree) for name, tree in trees.items()}
    bad = []
    for path in sorted(root.rglob("*.py")):
        here = module_name(path, root)
        tree = trees[here]
        aliases: dict[str, str] = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                name = module_name(path, root)
                package = name if path.name == "__init__.py" else name.rpartition(".")[0]
                base = node.module or ""
                if node.level:
                    parts = package.split(".")
                    base = ".".join(parts[:len(parts) - (node.level - 1)]
                                    + ([node.module] if node.module else []))
                for a in node.names:
                    if _private(a.name) and base.split(".")[0] == root.name:
                        bad.append(f"{path.relative_to(root.parent)}:{node.lineno}: "
                                   f"from {base} import {a.name}")
                    if f"{base}.{a.name}" in modules:
                        aliases[a.asname or a.name] = f"{base}.{a.name}"
            elif isinstance(node, ast.Import):
                aliases.update((a.asname, a.name) for a in node.names
                               if a.name in modules and a.asname)
        for node in ast.walk(tree):
            if not (isinstance(node, ast.Attribute) and _private(node.attr)):
                continue
            where = f"{path.relative_to(root.parent)}:{node.lineno}: "
            if isinstance(node.value, ast.Name) and node.value.id in aliases:
                bad.append(where + f"{aliases[node.value.id]}.{node.attr}")
            elif isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
                continue
            elif owners := sorted(m for m, names in defined.items()
                                  if m != here and node.attr in names):
                bad.append(where + f"{ast.unparse(node.value)}.{node.attr} "
                           f"(defined in {', '.join(owners)})")
    return bad


def private_definitions(tree: ast.Module) -> set[str]:
    """The private names a module defines: functions, classes and methods,
    names it assigns (module or class level, annotated fields too) and
    attributes it assigns on any object (``self._x = ...``)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            out.add(node.id)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            out.add(node.attr)
    return {n for n in out if _private(n)}


def test_no_private_name_is_used_outside_its_module():
    assert private_uses() == []


def test_the_private_name_check_sees_one(tmp_path):
    pkg = tmp_path / "cbf_filter"
    (pkg / "core").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "core" / "__init__.py").write_text("")
    (pkg / "core" / "a.py").write_text("def _helper():\n    return 1\n")
    (pkg / "core" / "b.py").write_text("from .a import _helper\n")
    (pkg / "core" / "c.py").write_text("from cbf_filter.core import a\nx = a._helper()\n")
    found = private_uses(pkg)
    assert len(found) == 2 and "import _helper" in found[0] and "a._helper" in found[1], found


def test_the_private_name_check_sees_one_through_an_object(tmp_path):
    """``obj._x`` is found when another module defines ``_x`` (as a method or
    an attribute), also when this module defines a ``_x`` of its own; a
    private name of this module only, or one reached through ``self``, is not."""
    pkg = tmp_path / "cbf_filter"
    (pkg / "core").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "core" / "__init__.py").write_text("")
    (pkg / "core" / "a.py").write_text(
        "class A:\n    def __init__(self):\n        self._tree = 1\n"
        "    def _rows(self):\n        return self._tree\n")
    (pkg / "core" / "b.py").write_text(
        "class B:\n    def __init__(self, a):\n        self.a, self._own = a, 2\n"
        "    def _rows(self):\n        return self.a._rows()\n"
        "    def f(self, other):\n        return other._own + self._own + self.a._tree\n")
    found = private_uses(pkg)
    assert [f.split(": ", 1)[1] for f in found] == [
        "self.a._rows (defined in cbf_filter.core.a)",
        "self.a._tree (defined in cbf_filter.core.a)"], found


# ------------------------------------------------------------------ import circles
def import_graph(root: Path = PKG) -> dict[str, dict[str, int]]:
    """Module -> {package module it imports: the first line that does}, over
    every module of ``root`` and every import statement (inside functions and
    ``if TYPE_CHECKING:`` too: a type is a dependency as well).

    ``from X import a`` is an edge to ``X.a`` when that is a module, else to
    ``X``; a name below a module (``import X.Y`` where ``Y`` is a class) is an
    edge to ``X``. The package ``__init__`` Python runs before a submodule is
    not an edge: it is how imports work, not what the module uses."""
    modules = {module_name(p, root): p for p in root.rglob("*.py")}

    def owner(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, dict[str, int]] = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges: dict[str, int] = {}
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mod = node.module or ""
                if node.level:
                    base = package.split(".")
                    mod = ".".join(base[:len(base) - (node.level - 1)] + ([mod] if mod else []))
                subs = [f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in modules]
                targets = subs if len(subs) == len(node.names) else subs + [mod]
            else:
                continue
            for target in map(owner, targets):
                if target is not None and target != name:
                    edges.setdefault(target, node.lineno)
        graph[name] = edges
    return graph


def circles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's
    algorithm, iterative: the package is deeper than no recursion limit, but
    a planted graph need not be), each sorted, in sorted order."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph.get(w, {})))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return sorted(found)


def _describe(comp: list[str], graph: dict[str, dict[str, int]]) -> str:
    """One circle with its edges: ``a:12 -> b`` (the line of ``a`` that imports ``b``)."""
    edges = [f"{a}:{line} -> {b}" for a in comp for b, line in sorted(graph[a].items())
             if b in comp]
    return " | ".join(comp) + "\n    " + "\n    ".join(edges)


def test_no_import_circle():
    """Every module can be read (and moved) after the modules it imports: no
    two modules of the package import each other, directly or around a circle."""
    graph = import_graph()
    found = circles(graph)
    assert not found, "import circles:\n" + "\n".join(_describe(c, graph) for c in found)


def test_the_circle_check_sees_one(tmp_path):
    """A circle through a function-level and a TYPE_CHECKING import is found;
    a package ``__init__`` importing its own submodule is not one."""
    pkg = tmp_path / "cbf_filter"
    (pkg / "core").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "core" / "__init__.py").write_text("from .d import D\n")
    (pkg / "core" / "a.py").write_text("def f():\n    from .b import g\n")
    (pkg / "core" / "b.py").write_text("from typing import TYPE_CHECKING\n"
                                       "if TYPE_CHECKING:\n    from cbf_filter.core.c import C\n")
    (pkg / "core" / "c.py").write_text("from cbf_filter.core import a\n")
    (pkg / "core" / "d.py").write_text("from . import c\nD = 1\n")
    graph = import_graph(pkg)
    assert circles(graph) == [["cbf_filter.core.a", "cbf_filter.core.b", "cbf_filter.core.c"]]


# ------------------------------------------------------------------ narrow interfaces
#: A function taking this many parameters (self/cls not counted) wants an
#: option object: a dataclass of the parameters that belong together.
MAX_PARAMETERS = 10


def wide_functions(root: Path = PKG, limit: int = MAX_PARAMETERS) -> list[str]:
    """``path:line name (n)`` of every function (methods and nested functions
    too) with ``limit`` or more named parameters, keyword-only ones included
    (``*args``/``**kwargs`` not counted)."""
    wide = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            a = node.args
            names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
            if names[:1] in (["self"], ["cls"]):
                names = names[1:]
            if len(names) >= limit:
                wide.append(f"{path.relative_to(root.parent)}:{node.lineno} {node.name} "
                            f"({len(names)})")
    return wide


def test_no_function_takes_ten_parameters():
    assert wide_functions() == []


def test_the_width_check_sees_one(tmp_path):
    pkg = tmp_path / "cbf_filter"
    pkg.mkdir()
    (pkg / "a.py").write_text(
        "def narrow(a, b, *, c=1):\n    pass\n"
        "class A:\n    def wide(self, a, b, c, d, e, f, g, h, i, *, j=0):\n        pass\n")
    assert wide_functions(pkg) == ["cbf_filter/a.py:4 wide (10)"]


# ------------------------------------------------------------------ the core's concepts
#: core's subpackages, in order: each imports only the ones before it (and the shared
#: leaves below), never a later one.
CORE_LAYERS = ("robot", "obstacles", "distance", "methods", "filter")
#: modules of core/ itself, imported by any layer; they import no layer.
CORE_LEAVES = ("paths", "stamps")


def layer_violations(root: Path = PKG) -> list[str]:
    bad = []
    for path in sorted((root / "core").rglob("*.py")):
        parts = path.relative_to(root / "core").with_suffix("").parts
        here = CORE_LAYERS.index(parts[0]) if parts[0] in CORE_LAYERS else -1
        for line, mod in imports(path, root):
            inner = mod.split(".")
            if inner[:2] != ["cbf_filter", "core"] or len(inner) < 3 or inner[2] not in CORE_LAYERS:
                continue
            if CORE_LAYERS.index(inner[2]) > here:
                bad.append(f"{path.relative_to(root.parent)}:{line}: imports {mod}")
    return bad


def test_core_subpackages_import_only_earlier_ones():
    assert sorted(p.name for p in (PKG / "core").iterdir() if p.is_dir() and p.name != "__pycache__") \
        == sorted(CORE_LAYERS)
    assert sorted(p.stem for p in (PKG / "core").glob("*.py")) == sorted(("__init__", *CORE_LEAVES))
    assert layer_violations() == []


def test_the_layer_check_sees_an_upward_import(tmp_path):
    fake = tmp_path / "cbf_filter"
    for sub in ("robot", "distance"):
        (fake / "core" / sub).mkdir(parents=True)
        (fake / "core" / sub / "__init__.py").write_text("")
    (fake / "core" / "robot" / "model.py").write_text("from ..distance.model import D\n")
    (fake / "core" / "paths.py").write_text("from cbf_filter.core.robot import model\n")
    (fake / "core" / "distance" / "model.py").write_text("from ..robot import model\nD = 1\n")
    assert layer_violations(fake) == [
        "cbf_filter/core/paths.py:1: imports cbf_filter.core.robot",
        "cbf_filter/core/paths.py:1: imports cbf_filter.core.robot.model",
        "cbf_filter/core/robot/model.py:1: imports cbf_filter.core.distance.model",
        "cbf_filter/core/robot/model.py:1: imports cbf_filter.core.distance.model.D"]
