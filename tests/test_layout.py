"""The package's layout: schemas at the bottom, the studies above the library, state keys in one place."""

import ast
from pathlib import Path

import lgpmarl

PACKAGE = Path(lgpmarl.__file__).parent
RUNTIME = ("torch", "torchrl", "tensordict", "gpytorch", "numpy", "scipy")


def imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    return names | {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}


def test_config_is_a_module_of_schemas():
    """config.py reads its options from lgpmarl.defaults only, which imports nothing of the library or torch."""
    used = imports(PACKAGE / "config.py")
    assert {m for m in used if m.startswith("lgpmarl")} == {"lgpmarl.defaults"}
    assert not {m for m in used | imports(PACKAGE / "defaults.py") if m.split(".")[0] in RUNTIME}
    assert not {m for m in imports(PACKAGE / "defaults.py") if m.startswith("lgpmarl")}


def test_the_library_never_imports_a_study():
    """The studies (lgpmarl/studies/) run the library; the library (and train/evaluate/plan) knows nothing of them."""
    offenders = []
    for path in [*PACKAGE.rglob("*.py"), *PACKAGE.parent.glob("*.py")]:
        if "studies" in path.parts:
            continue
        if any(m.startswith("lgpmarl.studies") for m in imports(path)):
            offenders.append(str(path.relative_to(PACKAGE.parent)))
    assert offenders == []


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(path): path for path in PACKAGE.rglob("*.py")}


def imported_modules(path: Path, local: bool = True) -> set[str]:
    """The lgpmarl modules ``path`` imports (``from a import b``: ``a.b`` where that is a module), those
    inside its functions too unless ``local`` is false."""
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree) if local else tree.body:
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:  # the package uses absolute imports only
            names |= {f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in MODULES else node.module
                      for a in node.names}
    return names & MODULES.keys()


def import_cycle(graph: dict[str, set[str]]) -> list[str]:
    """One cycle of ``graph`` (module -> the modules it imports) as [a, b, ..., a]; [] when it has none."""
    state: dict[str, str] = {}  # "open" while on the current path, then "done"
    path: list[str] = []

    def visit(node: str) -> list[str]:
        state[node] = "open"
        path.append(node)
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == "open":
                return [*path[path.index(dep):], dep]
            if dep not in state and (cycle := visit(dep)):
                return cycle
        state[node] = "done"
        path.pop()
        return []

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return []


def test_no_import_circle():
    """No two studies need each other, even through an import inside a function (two studies that do are
    one study, or share a piece that belongs to a third); and no import circle among the whole package's
    module-level imports, whose order would decide what half-initialised module a name is read from.

    The library's function-local imports are left out: ``lgpmarl.planners`` makes its planners from
    their own modules, which subclass its ``Planner``."""
    studies = {name: imported_modules(path) for name, path in MODULES.items() if name.startswith("lgpmarl.studies.")}
    assert import_cycle({name: deps & studies.keys() for name, deps in studies.items()}) == []
    assert import_cycle({name: imported_modules(path, local=False) for name, path in MODULES.items()}) == []


def test_an_import_circle_is_found():
    assert import_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert import_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) == []


def test_state_keys_are_spelled_once():
    """The mission state's keys are constants of lgpmarl.keys; no other module spells them out."""
    spelled = []
    for path in PACKAGE.rglob("*.py"):
        if path.name == "keys.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and node.value in ("model_mu", "model_sigma", "sample_gap", "budget_left"):
                spelled.append(f"{path.name}:{node.lineno}")
    assert spelled == []
