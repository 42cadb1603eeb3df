"""The package's dependencies run one way (README, "Architecture"): every module, lazy imports inside
functions included, imports only its own layer or lower ones, and the library never imports the CLIs of
`dataset_builders`. Each module also imports cleanly on its own."""

import ast
import importlib
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "lerobot_avoid_everything"

# Lowest first; a module may import its own layer and the ones before it.
LAYERS = (
    (
        "core",
        {
            "_validation",
            "_caching",
            "_cli",
            "_resources",
            "contract",
            "results_table",
            "checkpoints",
            "robot",
            "geometry",
        },
    ),
    ("collision and task", {"collision", "task"}),
    ("scenes and expert", {"scenes", "expert"}),
    ("policy, sim, data", {"policy", "sim", "data"}),
    ("evaluation, finetune, real", {"evaluation", "finetune", "real"}),
    ("demo", {"demo"}),
)
LAYER_OF = {part: i for i, (_, parts) in enumerate(LAYERS) for part in parts}


def _modules() -> list[str]:
    names = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        names.append(".".join(parts))
    return names


def _path(module: str) -> Path:
    p = PACKAGE.parent.joinpath(*module.split("."))
    return p / "__init__.py" if p.is_dir() else p.with_suffix(".py")


def _imports(source: str) -> set[str]:
    """Every module an import statement names, at any depth (lazy imports in function bodies included)."""
    out = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"relative import of {node.module!r}: the package imports absolutely"
            out.add(node.module)
    return out


def _layer(module: str) -> int | None:
    parts = module.split(".")
    if parts[0] != "lerobot_avoid_everything" or len(parts) < 2:
        return None
    if parts[1] not in LAYER_OF:
        raise AssertionError(f"{module}: not placed in a layer; add it to LAYERS (and to the README's diagram)")
    return LAYER_OF[parts[1]]


def _violations(module: str, imports: set[str]) -> list[str]:
    own, wrong = _layer(module), []
    for target in sorted(imports):
        if target.split(".")[0] == "dataset_builders":
            wrong.append(f"{module} imports the CLI package {target}")
        theirs = _layer(target)
        if own is not None and theirs is not None and theirs > own:
            wrong.append(f"{module} ({LAYERS[own][0]}) imports {target} ({LAYERS[theirs][0]})")
    return wrong


def test_every_module_imports_only_its_layer_or_lower():
    wrong = [v for m in _modules() for v in _violations(m, _imports(_path(m).read_text()))]
    assert not wrong, "imports against the layering:\n" + "\n".join(wrong)


def test_the_check_sees_a_wrong_arrow_in_a_function_body():
    lazy = "def f():\n    from lerobot_avoid_everything.evaluation.metrics import judge_trajectory\n"
    assert _violations("lerobot_avoid_everything.sim.env", _imports(lazy))
    assert _violations("lerobot_avoid_everything.policy.card", _imports("import dataset_builders.generate\n"))
    assert not _violations("lerobot_avoid_everything.evaluation.runner", _imports(lazy))


@pytest.mark.parametrize("module", [m for m in _modules() if not m.endswith("__main__")])
def test_module_imports_on_its_own(module):
    importlib.import_module(module)
