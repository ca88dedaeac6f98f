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
    """The studies (lgpmarl/studies/) run the library; the library (and train/evaluate/plan) knows nothing of them.

    The old module names of moved studies (``lgpmarl/grid.py`` ...) are the one exception: they point there."""
    offenders = []
    for path in [*PACKAGE.rglob("*.py"), *PACKAGE.parent.glob("*.py")]:
        if "studies" in path.parts or path.read_text().startswith('"""Moved to ``lgpmarl.studies.'):
            continue
        if any(m.startswith("lgpmarl.studies") for m in imports(path)):
            offenders.append(str(path.relative_to(PACKAGE.parent)))
    assert offenders == []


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
