"""The layering of DESIGN.md's table, held by a test: every import of every module, lazy ones included.

Each package sits in one layer; a layer may import only the layers listed for it (arrows point one way,
down the table). On top of the arrows: no import loop between modules anywhere (a loop through lazy
imports is still a loop: it only waits for the first call to bite), and no loop between the feature
packages. A failure names the file, the line and the import that breaks the rule.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
OURS = ("kinematics", "skin_preview", "controller", "sim")

#: Feature packages under controller/ (DESIGN's row "controller/live/, calibration/, gltf/, later audio/, bake/").
FEATURES = ("live", "calibration", "gltf", "audio", "bake", "dmx", "timecode")

#: layer -> the layers it may import (itself included).
ALLOWED: dict[str, frozenset[str]] = {
    "kinematics": frozenset({"kinematics"}),
    "skin_preview": frozenset({"kinematics", "skin_preview"}),
    "core": frozenset({"kinematics", "core"}),
    "dynamixel": frozenset({"kinematics", "core", "dynamixel"}),
    "sim": frozenset({"kinematics", "core", "dynamixel", "sim"}),
    "features": frozenset({"kinematics", "core", "dynamixel", "skin_preview", "features"}),
    "cli": frozenset({"kinematics", "core", "dynamixel", "skin_preview", "features", "sim", "cli"}),
}

#: Modules allowed past MAX_MODULE_LINES, each with the reason a reader accepts.
MAX_MODULE_LINES = 500
LONG_MODULES = {
    "controller/dynamixel/protocol.py": "the Protocol 2.0 codec: every packet kind's builder and parser, one "
                                        "module that both the bus and the emulator use",
}


def layer_of(module: str) -> str | None:
    """The layer of a dotted module name of ours, or None for a module that is not ours."""
    parts = module.split(".")
    top = parts[0]
    if top not in OURS:
        return None
    if top != "controller":
        return top
    if len(parts) == 1:
        return "core"
    if parts[1] == "cli":
        return "cli"
    if parts[1] == "dynamixel":
        return "dynamixel"
    if parts[1] in FEATURES:
        return "features"
    return "core"


@dataclass(frozen=True)
class Import:
    path: Path     # the importing file
    line: int
    source: str    # the importing module, dotted
    target: str    # the imported module, dotted (a submodule where `from pkg import sub` names one)
    text: str      # the statement as written, for the message


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _resolve(node: ast.ImportFrom, source: str, is_package: bool) -> str:
    if not node.level:
        return node.module or ""
    base = source.split(".") if is_package else source.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(path: Path, root: Path, modules: set[str]) -> list[Import]:
    """Every import statement in `path` (module level and inside functions), targets resolved to modules."""
    source = module_name(path, root)
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    lines = path.read_text(encoding="utf-8").splitlines()
    found: list[Import] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(node, source, path.name == "__init__.py")
            # `from pkg import sub` imports the submodule pkg.sub where there is one, else pkg itself.
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
        else:
            continue
        text = lines[node.lineno - 1].strip()
        for target in dict.fromkeys(targets):
            if layer_of(target) is not None:
                found.append(Import(path, node.lineno, source, target, text))
    return found


def our_files(root: Path) -> list[Path]:
    return sorted(p for top in OURS for p in (root / top).rglob("*.py"))


def layering_problems(root: Path) -> list[str]:
    """Every import in the packages under `root` that breaks an arrow, as 'file:line: ...' lines."""
    files = our_files(root)
    modules = {module_name(p, root) for p in files}
    problems = []
    for path in files:
        for imp in imports_of(path, root, modules):
            src, dst = layer_of(imp.source), layer_of(imp.target)
            if dst not in ALLOWED[src]:
                problems.append(f"{imp.path.relative_to(root)}:{imp.line}: `{imp.text}`: the {src} layer may not "
                                f"import {imp.target} ({dst}); it may import {', '.join(sorted(ALLOWED[src]))}")
    return problems


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10_000))
    try:
        for v in sorted(graph):
            if v not in index:
                visit(v)
    finally:
        sys.setrecursionlimit(limit)
    return out


def loop_problems(root: Path) -> list[str]:
    """Import loops between modules (lazy imports included), and between feature packages."""
    files = our_files(root)
    modules = {module_name(p, root) for p in files}
    edges: dict[str, list[Import]] = {}
    for path in files:
        for imp in imports_of(path, root, modules):
            if imp.target != imp.source and imp.target in modules:
                edges.setdefault(imp.source, []).append(imp)
    problems = []
    graph = {m: {i.target for i in imps} for m, imps in edges.items()}
    for component in _cycles(graph):
        inside = set(component)
        where = [f"{i.path.relative_to(root)}:{i.line} `{i.text}`" for m in component for i in edges.get(m, ())
                 if i.target in inside]
        problems.append(f"import loop between {', '.join(component)}: {'; '.join(where)}")

    def feature(module: str) -> str | None:
        parts = module.split(".")
        return ".".join(parts[:2]) if len(parts) > 1 and parts[0] == "controller" and parts[1] in FEATURES else None

    pkg_graph: dict[str, set[str]] = {}
    for m, imps in edges.items():
        for i in imps:
            a, b = feature(m), feature(i.target)
            if a and b and a != b:
                pkg_graph.setdefault(a, set()).add(b)
    for component in _cycles(pkg_graph):
        problems.append(f"import loop between the feature packages {', '.join(component)}")
    return problems


def test_every_import_follows_the_arrows():
    problems = layering_problems(ROOT)
    assert not problems, "\n".join(problems)


def test_no_import_loops():
    problems = loop_problems(ROOT)
    assert not problems, "\n".join(problems)


def test_no_module_is_too_long_without_a_reason():
    long = []
    for path in our_files(ROOT):
        rel = path.relative_to(ROOT).as_posix()
        n = len(path.read_text(encoding="utf-8").splitlines())
        if n > MAX_MODULE_LINES and rel not in LONG_MODULES:
            long.append(f"{rel}: {n} lines (over {MAX_MODULE_LINES}); split it along its seams, or give the "
                        "reason in LONG_MODULES")
    assert not long, "\n".join(long)


def test_a_module_of_every_layer_exists():
    layers = {layer_of(module_name(p, ROOT)) for p in our_files(ROOT)}
    assert layers == set(ALLOWED)


# --- the guard itself: it fails, naming the file, the line and the import ----------------------------------

def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    for top in OURS:
        (tmp_path / top).mkdir(exist_ok=True)
        (tmp_path / top / "__init__.py").touch()
    return tmp_path


def test_a_broken_arrow_is_named_with_its_file_and_line(tmp_path):
    root = _tree(tmp_path, {
        "kinematics/rig.py": "import numpy\n",
        "sim/model.py": "def shell_arrays(rig):\n    from skin_preview.shell import shell_for\n    return shell_for(rig)\n",
        "skin_preview/shell.py": "X = 1\n",
        "controller/player.py": "from .dynamixel import bus\n",
        "controller/dynamixel/__init__.py": "",
        "controller/dynamixel/bus.py": "",
    })
    problems = layering_problems(root)
    assert len(problems) == 2
    assert problems[0].startswith("controller/player.py:1: `from .dynamixel import bus`: the core layer may not "
                                  "import controller.dynamixel.bus (dynamixel)")
    assert problems[1].startswith("sim/model.py:2: `from skin_preview.shell import shell_for`: the sim layer may "
                                  "not import skin_preview.shell (skin_preview)")


def test_a_lazy_import_loop_is_found(tmp_path):
    root = _tree(tmp_path, {
        "skin_preview/skinning.py": "from skin_preview import kernels\n",
        "skin_preview/kernels.py": "def f():\n    from .skinning import skin\n",
        "controller/live/__init__.py": "",
        "controller/live/desk.py": "from controller.calibration import wizard\n",
        "controller/calibration/__init__.py": "",
        "controller/calibration/wizard.py": "def f():\n    import controller.live.teach\n",
        "controller/live/teach.py": "",
    })
    problems = loop_problems(root)
    assert any(p.startswith("import loop between skin_preview.kernels, skin_preview.skinning: ")
               and "skin_preview/kernels.py:2 `from .skinning import skin`" in p for p in problems), problems
    assert "import loop between the feature packages controller.calibration, controller.live" in problems
