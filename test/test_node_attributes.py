"""Every attribute of a node class is set in its ``__init__``, checked on the source.

A node whose attributes appear only once the robot is known (a ``_start``
callback, a first message) is read by its callbacks and its exit path in
states where some of them do not exist yet; setting all of them in
``__init__`` (None or empty until they are known) makes the node's state one
list. "Set in ``__init__``" counts what ``__init__`` assigns itself, what the
methods it calls (``self.reset()``) assign, and the same for every base class
defined in ``cbf_filter/nodes``; methods a class inherits from such a base
(a mixin without ``__init__``) are checked against the class that uses it.
"""
from __future__ import annotations

import ast
from pathlib import Path

NODES = Path(__file__).resolve().parents[1] / "cbf_filter" / "nodes"


def assigned(fn: ast.AST) -> set[str]:
    """Names ``x`` of every ``self.x = ...``, ``self.x: T = ...``, ``self.x += ...``
    in ``fn`` (tuple targets included)."""
    out = set()
    for node in ast.walk(fn):
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, (ast.AnnAssign, ast.AugAssign)):
            targets = [node.target]
        else:
            continue
        for target in targets:
            for e in ast.walk(target):
                if (isinstance(e, ast.Attribute) and isinstance(e.ctx, ast.Store)
                        and isinstance(e.value, ast.Name) and e.value.id == "self"):
                    out.add(e.attr)
    return out


def classes(root: Path) -> dict[str, ast.ClassDef]:
    """Every top-level class of the modules under ``root``, by name."""
    out = {}
    for path in sorted(root.glob("*.py")):
        for node in ast.parse(path.read_text(encoding="utf-8"), str(path)).body:
            if isinstance(node, ast.ClassDef):
                out[node.name] = node
    return out


def methods(cls: ast.ClassDef, known: dict[str, ast.ClassDef]) -> dict[str, ast.FunctionDef]:
    """The methods of ``cls`` and of its bases in ``known`` (the class's own win)."""
    out: dict[str, ast.FunctionDef] = {}
    for base in cls.bases:
        if isinstance(base, ast.Name) and base.id in known:
            out.update(methods(known[base.id], known))
    out.update({m.name: m for m in cls.body if isinstance(m, ast.FunctionDef)})
    return out


def set_by_init(cls: ast.ClassDef, known: dict[str, ast.ClassDef]) -> set[str]:
    """What the ``__init__`` of ``cls`` and of its bases in ``known`` assign,
    directly or through the ``self.<method>()`` calls they make."""
    out = set()
    for base in cls.bases:
        if isinstance(base, ast.Name) and base.id in known:
            out |= set_by_init(known[base.id], known)
    own = {m.name: m for m in cls.body if isinstance(m, ast.FunctionDef)}
    if "__init__" not in own:
        return out
    every = methods(cls, known)
    init = own["__init__"]
    out |= assigned(init)
    for node in ast.walk(init):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and isinstance(node.func.value, ast.Name) and node.func.value.id == "self"
                and node.func.attr in every):
            out |= assigned(every[node.func.attr])
    return out


def late_attributes(root: Path) -> list[str]:
    """``Class.method: attr`` for every attribute a method sets that ``__init__`` does not."""
    known = classes(root)
    bad = []
    for name, cls in known.items():
        if not any(isinstance(m, ast.FunctionDef) and m.name == "__init__" for m in cls.body):
            continue  # a mixin: checked through the classes that define __init__
        init = set_by_init(cls, known)
        for mname, m in methods(cls, known).items():
            bad += [f"{name}.{mname}: {a}" for a in sorted(assigned(m) - init)]
    return sorted(set(bad))


def test_node_classes_set_every_attribute_in_init():
    assert late_attributes(NODES) == []


def test_an_attribute_first_set_in_a_callback_is_seen(tmp_path):
    (tmp_path / "base.py").write_text(
        "class Mixin:\n"
        "    def tick(self):\n"
        "        self.count += 1\n"
        "        self.late = 1\n")
    (tmp_path / "node.py").write_text(
        "class Node(Mixin):\n"
        "    def __init__(self):\n"
        "        self.count = 0\n"
        "        self.reset()\n"
        "    def reset(self):\n"
        "        self.a, self.b = None, None\n"
        "    def _start(self, robot):\n"
        "        self.a = robot\n"
        "        self.robot: object = robot\n")
    assert late_attributes(tmp_path) == ["Node._start: robot", "Node.tick: late"]
