"""The layers import one way: models -> controllers -> twin -> analysis -> experiments -> cli.

Walks every module's imports with ``ast`` (lazy imports inside functions included): a
lower layer that imports a higher one fails here, naming the file and the import.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
LAYERS = ("models", "controllers", "twin", "analysis", "experiments", "cli")
FOLDERS = {
    "models": ROOT / "models",
    "controllers": ROOT / "controllers",
    "twin": ROOT / "twin",
    "analysis": ROOT / "analysis",
    "experiments": ROOT / "experiments",
    "cli": ROOT / "src" / "kilotwin" / "cli",
}


def _imported_layers(path: Path) -> list[tuple[str, str]]:
    """(module imported, its layer) for every kilotwin import in the file."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "kilotwin" and len(parts) > 1 and parts[1] in LAYERS:
                out.append((name, parts[1]))
    return out


@pytest.mark.parametrize("layer", LAYERS)
def test_no_layer_imports_a_higher_one(layer):
    rank = LAYERS.index(layer)
    wrong = [
        f"{path.relative_to(ROOT)} imports {name}"
        for path in sorted(FOLDERS[layer].rglob("*.py"))
        for name, other in _imported_layers(path)
        if LAYERS.index(other) > rank
    ]
    assert not wrong, "\n".join(wrong)


def test_the_walk_sees_lazy_imports(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    from kilotwin.cli import main\n")
    assert _imported_layers(probe) == [("kilotwin.cli", "cli")]


LIGHT_MODULES = (
    "kilotwin.twin.scenario",
    "kilotwin.twin.measures",
    "kilotwin.models.layout",
    "kilotwin.models.kilobot",
    "kilotwin.models.fidelity",
)


@pytest.mark.parametrize("module", LIGHT_MODULES)
def test_configuration_layout_and_measures_load_without_mujoco_or_casadi(module):
    """In a fresh interpreter, importing them and validating a scenario loads neither."""
    code = (
        f"import sys, {module}\n"
        "from kilotwin.twin.scenario import builtin\n"
        "builtin('straight', 3, 3).validate()\n"
        "heavy = [m for m in ('mujoco', 'casadi') if m in sys.modules]\n"
        "print(','.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def _module_names() -> dict[str, Path]:
    """kilotwin.<layer>.<module> -> its file, for every module of every layer."""
    out = {}
    for layer, folder in FOLDERS.items():
        for path in folder.rglob("*.py"):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(["kilotwin", layer, *parts])] = path
    return out


def _import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Each module's kilotwin imports, lazy and TYPE_CHECKING ones included: ``from a import
    b`` counts as importing ``a.b`` where that is a module."""
    graph = {}
    for name, path in modules.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                found = [alias.name for alias in node.names]
            else:
                continue
            deps |= {d for d in found if d in modules and d != name}
        graph[name] = deps
    return graph


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected groups of more than one module (Tarjan, iterative)."""
    index, low, on_stack, stack, found = {}, {}, set(), [], []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    group = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        group.append(member)
                        if member == node:
                            break
                    if len(group) > 1:
                        found.append(sorted(group))
            elif child not in index:
                index[child] = low[child] = len(index)
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(graph[child]))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])
    return found


def test_no_module_imports_itself_round_a_circle():
    """Issue 27: twin/firmware.py and twin/compiled_runtime.py imported each other."""
    assert _circles(_import_graph(_module_names())) == []


def test_the_circle_finder_finds_a_circle_and_only_it():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert _circles(graph) == [["a", "b", "c"]]
