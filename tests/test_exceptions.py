"""Errors derive from CdspError, keep their data, and survive pickling; the public API raises them."""

import argparse
import ast
import builtins
import functools
import importlib
import pickle
import typing
from pathlib import Path

import numpy as np
import pytest

import cdsp
from cdsp import metrics
from cdsp.bench.lasa import run_lasa_benchmark
from cdsp.bench.runner import BenchmarkInterrupted
from cdsp.exceptions import (
    CdspError,
    CertificateError,
    DemonstrationError,
    MetricInputError,
    MissingExtraError,
    ModelFileError,
    SolverError,
)
from cdsp.io import register_kind
from cdsp.recordings import Preprocessing, UniformClock, read_recordings
from cdsp.spaces import quaternion

ERRORS = [
    (DemonstrationError("bad demo", index=3), {"index": 3}),
    (DemonstrationError("bad demo"), {"index": None}),
    (MetricInputError("bad input", argument="repro_x"), {"argument": "repro_x"}),
    (SolverError("ipopt failed", status="Invalid_Number_Detected", iterations=12),
     {"status": "Invalid_Number_Detected", "iterations": 12}),
    (CertificateError("not contracting", status="Maximum_Iterations_Exceeded",
                      worst_eigenvalue=0.25),
     {"status": "Maximum_Iterations_Exceeded", "worst_eigenvalue": 0.25}),
    (ModelFileError("corrupt", path="/tmp/model.json"), {"path": "/tmp/model.json"}),
    (MissingExtraError("no robots", extra="robots", modules=("pinocchio",)), {"extra": "robots", "modules": ("pinocchio",)}),
]  # fmt: skip


@pytest.mark.parametrize(("error", "data"), ERRORS)
def test_error_keeps_message_and_data(error, data):
    """Each error derives from CdspError, keeps its message and exposes its data."""
    assert isinstance(error, CdspError)
    assert str(error) == error.args[0]
    for name, value in data.items():
        assert getattr(error, name) == value


@pytest.mark.parametrize(("error", "data"), ERRORS)
def test_error_survives_pickling(error, data):
    """An error sent back from a worker process keeps its type, message and data."""
    copy = pickle.loads(pickle.dumps(error))
    assert type(copy) is type(error)
    assert str(copy) == str(error)
    for name, value in data.items():
        assert getattr(copy, name) == value


@pytest.mark.parametrize("error_type", [DemonstrationError, MetricInputError])
def test_input_errors_are_value_errors(error_type):
    """Errors about bad input can also be caught as ValueError."""
    assert issubclass(error_type, ValueError)



# ----------------------------------------------------- the public API with bad arguments


@functools.cache
def _demos():
    from cdsp.datasets.lasa import load_lasa

    return tuple(load_lasa("Angle")[:2])


@functools.cache
def _model():
    """A small fitted 2-D model."""
    return cdsp.fit(list(_demos()), n_components=2, refine=False)


class _NotAPrimitive:
    pass


def _robots():
    import robots

    return robots


def _play_a_2d_model():
    from robots.baxter import BaxterArm
    from robots.playback import play

    play(BaxterArm("right"), _model(), duration=0.1)


_ANGLE = ["Angle"]
POUR = Path(__file__).resolve().parents[1] / "robots" / "demos" / "data" / "pour.npy"

#: (id, call): each call gets a bad argument and must raise a CdspError saying what is wrong.
BAD_CALLS = [
    ("fit: unknown method", lambda: cdsp.fit(list(_demos()), method="nope")),
    ("fit: no demonstrations", lambda: cdsp.fit([])),
    ("fit: non-integer n_components", lambda: cdsp.fit(list(_demos()), n_components=2.5)),
    ("fit: negative gamma", lambda: cdsp.fit(list(_demos()), gamma=-1.0)),
    ("Demonstration: time runs backwards", lambda: cdsp.Demonstration.from_positions([1.0, 0.0, 2.0], [[0, 0], [1, 1], [2, 2]])),
    ("load: missing file", lambda: cdsp.load("/nonexistent/model.json")),
    ("save: not a primitive", lambda: cdsp.save(_NotAPrimitive(), "/nonexistent/never.json")),
    ("register_kind: no to_dict", lambda: register_kind("mine", _NotAPrimitive)),
    ("register_kind: a taken kind", lambda: register_kind("position", cdsp.OrientationPrimitive)),
    ("velocity: wrong dimension", lambda: _model().velocity(np.zeros(3))),
    ("rollout: negative dt", lambda: _model().rollout([1.0, 2.0], -0.1, n_steps=3)),
    ("with_goal: wrong shape", lambda: _model().with_goal([1.0, 2.0, 3.0])),
    ("quaternion: not unit", lambda: quaternion.check_unit([1.0, 1.0, 0.0, 0.0])),
    ("metric: mismatched shapes", lambda: metrics.velocity_rmse(np.zeros((3, 2)), np.zeros((4, 2)))),
    ("UniformClock: neither rate nor duration", lambda: UniformClock()),
    ("UniformClock: negative rate", lambda: UniformClock(rate_hz=-1.0)),
    ("Preprocessing: unknown resample", lambda: Preprocessing(resample="sometimes")),
    ("Preprocessing: negative dt", lambda: Preprocessing(dt=-1.0)),
    ("read_recordings: missing file", lambda: read_recordings(["/nonexistent.csv"])),
    ("read_recordings: unknown kind", lambda: read_recordings([POUR], kind="velocity", columns="t,px,py,pz,qw,qx,qy,qz")),
    ("bench: unknown protocol", lambda: run_lasa_benchmark(_ANGLE, ["cdsp"], protocol="most")),
    ("bench: zero jobs", lambda: run_lasa_benchmark(_ANGLE, ["cdsp"], jobs=0)),
    ("bench: unknown method", lambda: run_lasa_benchmark(_ANGLE, ["nope"])),
    ("robots.playback.play: a 2-D model", _play_a_2d_model),
    ("robots.playback.Push: a time that is no number", lambda: _robots().Push("soon", gripper_displacement=[0.0, 0.0, 0.1])),
    ("robots.playback.GoalChange: a position that is no number", lambda: _robots().GoalChange(1.0, position="up")),
    ("robots.BaxterArm: unknown arm", lambda: _robots().BaxterArm("middle")),
    ("robots.BaxterArm: joint angles that are no numbers", lambda: _robots().BaxterArm("right").check_configuration("rest")),
]  # fmt: skip


@pytest.mark.parametrize("call", [call for _, call in BAD_CALLS], ids=[name for name, _ in BAD_CALLS])
def test_public_entry_points_raise_cdsp_errors(call):
    """Bad input to a public function raises a CdspError with a message (was ValueError, TypeError, AttributeError)."""
    with pytest.raises(CdspError) as error:
        call()
    assert str(error.value).strip()


# ------------------------------------------- every raise in the library names a CdspError

ROOT = Path(__file__).resolve().parents[1]

#: The only other exceptions library code may raise, each where a protocol demands it.
ALLOWED = {
    argparse.ArgumentTypeError: "how an option's value type tells argparse that a value is bad (a usage error, exit 2)",
    AttributeError: "what a module's __getattr__ must raise for an unknown name (robots/__init__.py)",
    SystemExit: "a script's exit code (python -m robots.cli)",
    BenchmarkInterrupted: "a KeyboardInterrupt, so that no task's `except Exception` swallows a stop by signal",
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _library_files() -> list[Path]:
    return sorted(path for folder in ("cdsp", "robots") for path in (ROOT / folder).rglob("*.py"))


@functools.cache
def _functions_by_name() -> dict[str, list[tuple[str, ast.expr | None]]]:
    """Every function defined in the library, by name: (its module, its return annotation)."""
    found: dict[str, list[tuple[str, ast.expr | None]]] = {}
    for path in _library_files():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                found.setdefault(node.name, []).append((_module_name(path), node.returns))
    return found


@functools.cache
def _local_imports(module: str) -> dict[str, object]:
    """Names imported inside the module's functions (``from cdsp.exceptions import X`` there)."""
    path = ROOT / Path(*module.split("."))
    path = path / "__init__.py" if path.is_dir() else path.with_suffix(".py")
    names: dict[str, object] = {}
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for alias in node.names:
                names[alias.asname or alias.name] = getattr(importlib.import_module(node.module), alias.name, None)
    return names


def _lookup(module: str, dotted: str) -> object:
    """The object a dotted name means in a module, or KeyError when it means none there."""
    first, *rest = dotted.split(".")
    namespace = {**_local_imports(module), **vars(importlib.import_module(module))}
    if first in namespace:
        value = namespace[first]
    elif hasattr(builtins, first):
        value = getattr(builtins, first)
    else:
        raise KeyError(dotted)
    for attribute in rest:
        value = getattr(value, attribute)
    return value


def _raised_types(module: str, expr: ast.expr) -> list[type]:
    """The classes a ``raise expr`` can raise: the class called, or what the function called returns."""
    target = expr.func if isinstance(expr, ast.Call) else expr
    name = ast.unparse(target)
    try:
        value = _lookup(module, name)
    except (KeyError, AttributeError):  # a local helper or a method of an instance: read its annotation
        definitions = _functions_by_name().get(name.rsplit(".", 1)[-1], [])
        assert definitions, f"{module}: cannot tell what `raise {ast.unparse(expr)}` raises"
        types = []
        for where, returns in definitions:
            if returns is not None and ast.unparse(returns) in ("NoReturn", "typing.NoReturn"):
                continue  # a function that never returns (argparse's error exits) is no error factory
            assert returns is not None, f"{where}: the error factory {name} has no return annotation"
            types.append(_lookup(where, ast.unparse(returns)))
        return types
    if isinstance(value, type):
        return [value]
    return [typing.get_type_hints(value)["return"]]


def _caught_names(tree: ast.AST) -> set[str]:
    """Names that hold an error caught elsewhere: ``except ... as name``, parameters, and their copies."""
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ExceptHandler) and node.name:
            names.add(node.name)
        elif isinstance(node, ast.arg):
            names.add(node.arg)
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Name) and node.value.id in names:
            names.update(target.id for target in node.targets if isinstance(target, ast.Name))
    return names


def _raises(path: Path) -> list[tuple[int, ast.expr]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    caught = _caught_names(tree)
    return sorted(
        (node.lineno, node.exc)
        for node in ast.walk(tree)
        if isinstance(node, ast.Raise) and node.exc is not None  # a bare `raise` re-raises
        and not (isinstance(node.exc, ast.Name) and node.exc.id in caught)  # re-raising a caught error
    )


def test_library_code_raises_only_cdsp_errors():
    """Every `raise` under cdsp/ and robots/ raises a CdspError subclass (or one of ALLOWED, where a protocol needs it)."""
    wrong = []
    count = 0
    for path in _library_files():
        module = _module_name(path)
        for line, expr in _raises(path):
            count += 1
            for raised in _raised_types(module, expr):
                if not (isinstance(raised, type) and (issubclass(raised, CdspError) or raised in ALLOWED)):
                    wrong.append(f"{path.relative_to(ROOT)}:{line}: raise {ast.unparse(expr)[:80]} ({raised!r})")
    assert count > 300, f"only {count} raise statements found: is the scan looking at the library?"
    assert not wrong, "library code raises errors that are not CdspErrors:\n" + "\n".join(wrong)


def test_the_raise_check_catches_a_plain_error(tmp_path):
    """The scan resolves names in the module: a ValueError is caught, a CdspError and a re-raise are not."""
    source = tmp_path / "sample.py"
    source.write_text(
        "def f(x):\n"
        "    try:\n        raise ParameterError('bad')\n    except ParameterError as exc:\n        raise exc\n"
        "    raise ValueError('bad')\n",
        encoding="utf-8",
    )
    raises = _raises(source)
    assert [ast.unparse(expr) for _, expr in raises] == ["ParameterError('bad')", "ValueError('bad')"]
    assert _raised_types("cdsp.exceptions", raises[0][1]) == [cdsp.ParameterError]
    assert _raised_types("cdsp.exceptions", raises[1][1]) == [ValueError]
