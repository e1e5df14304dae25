"""The shape of the code base: the import graph and the length of functions and modules.

The rules (DEVELOPERS' guide, issue 12; README "Where things go", issue 21): ``rig`` uses
``calibration`` and ``guidance``; those two never import ``rig`` or each other; the import
graph of the project's modules has no cycle (function-level imports included, ``if
TYPE_CHECKING:`` imports not: they never run); inside ``rig``, the readers (``rig.io``) import
none of the detection passes, the recordings, the synthetic data, the demo, the mission or the
command line; only the demo, the command line (and the tests) import the synthetic data; only
the command line imports ``argparse``; no function body is longer than 80 lines and no module
longer than 800 code lines unless its docstring says why (a sentence with "long because").

A package named here that does not exist (yet) holds no module: its rules hold trivially.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("calibration", "rig", "guidance")
MAX_BODY_LINES = 80
#: Code lines (neither blank nor a comment; docstrings count) a module may have.
MAX_MODULE_LINES = 800


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            parts = list(path.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = path
    return mods


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Project modules that module ``name`` imports, anywhere in its body."""
    is_pkg = path.name == "__init__.py"
    out = set()
    tree = ast.parse(path.read_text())
    # imports under ``if TYPE_CHECKING:`` are for annotations only: never executed
    typing_only = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                   and "TYPE_CHECKING" in ast.unparse(node.test)
                   for stmt in node.body for n in ast.walk(stmt)}
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                base = base[: len(base) - node.level + (1 if is_pkg else 0)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            targets = [f"{prefix}.{a.name}" if f"{prefix}.{a.name}" in modules else prefix
                       for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in modules:  # ``import a.b.c`` of a non-module attribute
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
    return out


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {m: _imports(m, p, modules) for m, p in modules.items()}


def _within(module: str, *packages: str) -> bool:
    """``module`` is one of ``packages`` or inside one of them."""
    return any(module == p or module.startswith(p + ".") for p in packages)


def _import_violations(importers: tuple[str, ...], forbidden: tuple[str, ...],
                       allowed: tuple[str, ...] = ()) -> list[str]:
    """``importer imports target`` for each module within ``importers`` (and not within
    ``allowed``) that imports a module within ``forbidden``."""
    return sorted(f"{mod} imports {dep}" for mod, deps in _graph().items()
                  if _within(mod, *importers) and not _within(mod, *allowed)
                  for dep in deps if _within(dep, *forbidden))


def test_calibration_and_guidance_import_neither_rig_nor_each_other():
    bad = []
    for mod, deps in _graph().items():
        top = mod.split(".")[0]
        for d in deps:
            other = d.split(".")[0]
            if top in ("calibration", "guidance") and other != top:
                bad.append(f"{mod} imports {d}")
    assert not bad, bad


def test_the_import_graph_has_no_cycle():
    graph = _graph()
    # Tarjan's strongly connected components; any component of 2+ modules is a cycle.
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v, counter=[0]):  # noqa: B006 - a counter shared by the recursion
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, cycles


def test_long_functions_say_why():
    long = []
    for path in _modules().values():
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            doc = ast.get_docstring(node) or ""
            body = node.body[1:] if doc and len(node.body) > 1 else node.body
            n = node.end_lineno - body[0].lineno + 1
            if n > MAX_BODY_LINES and "long because" not in doc.lower():
                long.append(f"{path.relative_to(REPO)}:{node.lineno} {node.name} ({n} lines)")
    assert not long, long


def test_the_readers_import_no_pass_recording_synthetic_data_or_application():
    """``rig.io`` reads (frames, corner cache); what reads is used by the passes, the
    recordings, the synthetic data, the demo, the mission and the commands, never the other
    way round."""
    bad = _import_violations(("rig.io",), ("rig.detection", "rig.viz", "rig.synth",
                                           "rig.demo", "rig.cli", "rig.mission"))
    assert not bad, bad


def test_only_the_demo_and_the_command_line_import_the_synthetic_data():
    """Real data never depends on made-up data: ``rig.synth`` is for the demo, ``rig
    synth``/``rig experiment`` and the tests (which are outside the graph)."""
    bad = _import_violations(("calibration", "rig", "guidance"), ("rig.synth",),
                             allowed=("rig.synth", "rig.demo", "rig.cli"))
    assert not bad, bad


def _program_mains(tree) -> set[int]:
    """ids of the nodes inside ``def main`` of a module run as a program (``python -m``,
    with an ``if __name__ == "__main__":`` block): the program's own command line."""
    runs = any(isinstance(n, ast.If) and "__main__" in ast.unparse(n.test) for n in tree.body)
    return {id(n) for f in tree.body if runs and isinstance(f, ast.FunctionDef)
            and f.name == "main" for n in ast.walk(f)}


def test_only_the_command_line_imports_argparse():
    """No library function sees ``argparse``: a command reads its options and calls the
    library with plain typed parameters.  The ``rig`` command line (``rig.cli``) and the
    ``main()`` of a module that is also a program (``python -m guidance.sim_server``)
    parse options; nothing else does."""
    bad = []
    for mod, path in _modules().items():
        if _within(mod, "rig.cli"):
            continue
        tree = ast.parse(path.read_text())
        mains = _program_mains(tree)
        for node in ast.walk(tree):
            if id(node) in mains:
                continue
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level
                     else [])
            if any(n == "argparse" or n.startswith("argparse.") for n in names):
                bad.append(f"{path.relative_to(REPO)}:{node.lineno} imports argparse")
    assert not bad, bad


def _code_lines(text: str) -> int:
    """Lines neither blank nor a comment (docstrings count)."""
    return sum(1 for line in text.splitlines()
               if line.strip() and not line.strip().startswith("#"))


def test_long_modules_say_why():
    long = []
    for path in _modules().values():
        text = path.read_text()
        n = _code_lines(text)
        doc = ast.get_docstring(ast.parse(text)) or ""
        if n > MAX_MODULE_LINES and "long because" not in doc.lower():
            long.append(f"{path.relative_to(REPO)} ({n} code lines)")
    assert not long, long


def test_the_rules_see_their_modules():
    """The layer rules are only as good as their prefixes: the packages they name that exist
    must hold modules the graph knows, and a known edge must count as a violation."""
    graph = _graph()
    assert any(_within(m, "rig.io") for m in graph)
    assert any(_within(m, "rig.synth") for m in graph)
    assert any(_within(m, "rig.cli") for m in graph)
    assert "rig.synth.paper_sim" in graph["rig.cli.experiment"]
    assert not _within("rig.iox", "rig.io") and _within("rig.io.atomic", "rig.io")
    assert _code_lines("x = 1\n\n# a comment\n    # another\ny = 2  # trailing\n") == 2


def test_the_graph_sees_the_imports():
    """The checks above are only as good as the graph: it must see known edges."""
    graph = _graph()
    assert "calibration.camera" in graph["calibration.calibrate"]
    assert "rig.errors" in graph["rig.cli.options"]
    assert "rig.cli.options" in graph["rig.cli.calibrate"]
    demo = [m for m in graph if _within(m, "rig.demo")]
    assert any(d.startswith("guidance") for m in demo for d in graph[m])
