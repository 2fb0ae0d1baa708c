"""The import rules of docs/architecture.md, checked on the source: a layer never imports the ones above it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Packages only an extra installs (pyproject.toml): the learning core must not import them at load.
OPTIONAL = ("pinocchio", "example_robot_data", "qpsolvers", "daqp", "toppra", "meshcat", "fast_simplification",
            "movement_primitives", "pytransform3d", "dtw", "tqdm", "matplotlib", "rosbags")  # fmt: skip

#: The learning core: what `pip install cdsp` (no extra) must be able to import and run.
CORE = ("cdsp/__init__.py", "cdsp/exceptions.py", "cdsp/io.py", "cdsp/methods.py", "cdsp/metrics.py",
        "cdsp/data", "cdsp/spaces", "cdsp/certificates", "cdsp/timing", "cdsp/primitives", "cdsp/learn",
        "cdsp/datasets", "cdsp/recordings", "cdsp/export", "cdsp/executor.py")  # fmt: skip


def _modules(*parts: str) -> list[Path]:
    out = []
    for part in parts:
        path = ROOT / part
        out.extend([path] if path.suffix == ".py" else sorted(path.rglob("*.py")))
    return out


def _imports(path: Path, *, top_level_only: bool = False) -> list[tuple[int, str]]:
    """``(line, module)`` of every import in ``path`` (or only those run when it is imported)."""
    tree = ast.parse(path.read_text(), str(path))
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    found = []
    for node in nodes:
        if isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
            if node.module == "cdsp":  # from cdsp import learn
                found.extend((node.lineno, f"cdsp.{alias.name}") for alias in node.names)
    return found


def _offenders(paths: list[Path], forbidden: tuple[str, ...], *, top_level_only: bool = False, root: Path = ROOT) -> list[str]:
    return [
        f"{path.relative_to(root)}:{line} imports {module}"
        for path in paths
        for line, module in _imports(path, top_level_only=top_level_only)
        if any(module == name or module.startswith(name + ".") for name in forbidden)
    ]


@pytest.mark.parametrize(
    ("layer", "forbidden"),
    [
        # models and their checks never depend on how they are learned, benchmarked or run from a shell
        (("cdsp/data", "cdsp/spaces", "cdsp/certificates", "cdsp/timing", "cdsp/primitives", "cdsp/io.py",
          "cdsp/methods.py", "cdsp/exceptions.py"), ("cdsp.learn", "cdsp.bench", "cdsp.cli", "robots")),  # fmt: skip
        (("cdsp/learn",), ("cdsp.bench", "cdsp.cli", "robots")),
        (("cdsp/bench",), ("cdsp.cli", "robots")),
        # skill libraries run on the benchmarks' runner, never on the command line or a robot
        (("cdsp/skills", "cdsp/executor.py"), ("cdsp.cli", "robots")),
        # the C export needs the models, never how they are learned, benchmarked or run from a shell
        (("cdsp/export",), ("cdsp.learn", "cdsp.bench", "cdsp.cli", "cdsp.intent", "cdsp.recordings", "robots")),
        # the library never imports the robots package (only the command line does)
        (("cdsp/data", "cdsp/learn", "cdsp/intent", "cdsp/recordings", "cdsp/datasets", "cdsp/bench", "cdsp/export"),
         ("robots",)),
    ],
)
def test_a_layer_never_imports_the_layers_above_it(layer, forbidden):
    assert _offenders(_modules(*layer), forbidden) == []


def test_the_learning_core_imports_no_optional_package_when_it_is_imported():
    assert _offenders(_modules(*CORE), OPTIONAL, top_level_only=True) == []


def test_the_check_finds_a_forbidden_import(tmp_path):
    module = tmp_path / "bad.py"
    module.write_text("import numpy\n\ndef f():\n    from cdsp.cli import main\n")
    assert _offenders([module], ("cdsp.cli",), root=tmp_path) == ["bad.py:4 imports cdsp.cli"]
    assert _offenders([module], ("cdsp.cli",), top_level_only=True, root=tmp_path) == []
    assert [m for _, m in _imports(module)] == ["numpy", "cdsp.cli"]
    assert [m for _, m in _imports(module, top_level_only=True)] == ["numpy"]
