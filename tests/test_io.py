"""Model files: exact round trips, atomic writes, and clear errors on bad files."""

import json
import os
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import cdsp.io
from cdsp.datasets.lasa import load_lasa
from cdsp.exceptions import CdspError, ModelFileError, ParameterError
from cdsp.io import (
    FORMAT_NAME,
    FORMAT_VERSION,
    load,
    register_kind,
    replacing,
    save,
    to_jsonable,
    write_json_atomic,
)


class Toy:
    """A minimal primitive kind: to_dict / from_dict around one array."""

    def __init__(self, weights):
        self.weights = np.asarray(weights, dtype=float)

    def to_dict(self):
        return {"weights": self.weights, "label": "toy", "n": np.int64(self.weights.size)}

    @classmethod
    def from_dict(cls, data):
        return cls(np.asarray(data["weights"], dtype=float))


@pytest.fixture
def toy_kind(monkeypatch):
    """Register the Toy kind in a private copy of the registry."""
    monkeypatch.setattr(cdsp.io, "_KINDS", dict(cdsp.io._kinds()))
    register_kind("toy", Toy)
    return Toy


@pytest.fixture(scope="module")
def primitive():
    """A real position primitive, fitted on LASA Angle with 2 components."""
    from cdsp.learn import fit

    return fit(load_lasa("Angle"), method="cdsp", n_components=2, seed=0)


def write_document(path, **changes):
    document = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "kind": "toy",
                "cdsp_version": "0", "model": {"weights": [1.0, 2.0]}}  # fmt: skip
    document.update(changes)
    for key, value in list(document.items()):
        if value is None:
            del document[key]
    path.write_text(json.dumps(document))
    return path


# --------------------------------------------------------------------- round trips


def test_round_trip_gives_identical_velocities(primitive, tmp_path):
    """A loaded primitive computes bit-identical velocities to the one saved."""
    path = save(primitive, tmp_path / "model.json")
    loaded = load(path)
    states = np.concatenate([demo.x for demo in load_lasa("Angle")])
    assert np.array_equal(loaded.velocity(states), primitive.velocity(states))
    assert np.array_equal(loaded.velocity(states[0]), primitive.velocity(states[0]))


def test_round_trip_keeps_the_model(primitive, tmp_path):
    """Goal, method, components, rate, metric, certificate and rollout survive a round trip."""
    loaded = load(save(primitive, tmp_path / "model.json"))
    assert type(loaded) is type(primitive)
    assert loaded.dim == primitive.dim
    assert np.array_equal(loaded.goal, primitive.goal)
    assert (loaded.method, loaded.n_components) == (primitive.method, primitive.n_components)
    assert loaded.gamma == primitive.gamma
    assert np.array_equal(loaded.metric, primitive.metric)
    assert loaded.certified_margin == primitive.certified_margin
    start = load_lasa("Angle")[0].x[0]
    assert np.array_equal(loaded.rollout(start, 0.01, n_steps=50).x,
                          primitive.rollout(start, 0.01, n_steps=50).x)  # fmt: skip


def test_saved_file_is_versioned_readable_json(primitive, tmp_path):
    """The file is plain JSON with format name, integer version, kind and cdsp version."""
    path = save(primitive, tmp_path / "model.json")
    document = json.loads(path.read_text(encoding="utf-8"))
    assert document["format"] == "cdsp-primitive"
    assert document["version"] == 1
    assert document["kind"] == "position"
    assert document["cdsp_version"] == cdsp.__version__
    assert isinstance(document["model"], dict)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=20))
def test_floats_round_trip_exactly(tmp_path_factory, values):
    """Every finite float64 is written so that it reads back to the same bits."""
    path = tmp_path_factory.mktemp("floats") / "values.json"
    write_json_atomic({"v": np.array(values)}, path)
    back = json.loads(path.read_text())["v"]
    assert np.array_equal(np.array(back).view(np.int64), np.array(values).view(np.int64))


def test_registered_kind_round_trips(toy_kind, tmp_path):
    """A kind added with register_kind is saved under its name and loaded by its class."""
    path = save(Toy([0.1, 1 / 3, -0.0]), tmp_path / "toy.json")
    assert json.loads(path.read_text())["kind"] == "toy"
    loaded = load(path)
    assert isinstance(loaded, Toy)
    assert np.array_equal(loaded.weights, [0.1, 1 / 3, -0.0])


def test_register_kind_refuses_a_taken_name(toy_kind):
    """Registering another class under an existing kind needs replace=True."""

    class Other(Toy):
        pass

    with pytest.raises(ValueError, match="already registered"):
        register_kind("toy", Other)
    register_kind("toy", Other, replace=True)
    assert cdsp.io.registered_kinds()["toy"] is Other


def test_save_refuses_an_unregistered_object(tmp_path):
    """Saving an object of no registered kind is a ModelFileError and writes nothing."""
    with pytest.raises(ModelFileError, match="cannot save a dict"):
        save({"weights": [1.0]}, tmp_path / "model.json")
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------- atomic writes


def test_failed_write_keeps_the_old_file(toy_kind, tmp_path, monkeypatch):
    """A serialisation that fails midway leaves the existing file intact and no temp file."""
    path = save(Toy([1.0, 2.0]), tmp_path / "model.json")
    before = path.read_bytes()
    real_dumps = json.dumps
    calls = []

    def failing_dumps(value, *args, **kwargs):
        calls.append(value)
        if len(calls) > 3:
            raise RuntimeError("disk on fire")
        return real_dumps(value, *args, **kwargs)

    monkeypatch.setattr(json, "dumps", failing_dumps)
    with pytest.raises(RuntimeError, match="disk on fire"):
        save(Toy([3.0, 4.0]), path)
    monkeypatch.undo()
    assert len(calls) > 3  # it did fail midway, after writing part of the document
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.json"]


def test_failed_write_creates_no_file(toy_kind, tmp_path, monkeypatch):
    """A write that fails before completion does not leave a partial target file."""

    def failing_fsync(fd):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(os, "fsync", failing_fsync)
    with pytest.raises(OSError):
        save(Toy([1.0]), tmp_path / "model.json")
    assert list(tmp_path.iterdir()) == []


def test_replacing_keeps_permissions_and_the_old_file_on_failure(tmp_path):
    """The shared atomic writer (JSON, CSV, PNG, HTML): old content and mode survive a failure."""
    path = tmp_path / "out.csv"
    path.write_text("old\n")
    os.chmod(path, 0o600)
    with pytest.raises(RuntimeError, match="half way"):
        with replacing(path) as tmp:
            tmp.write_text("new, but not fin")
            raise RuntimeError("half way")
    assert path.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]
    with replacing(path) as tmp:
        tmp.write_text("new\n")
    assert path.read_text() == "new\n" and (path.stat().st_mode & 0o777) == 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


def test_save_replaces_an_existing_file(toy_kind, tmp_path):
    """Saving over a file replaces its content."""
    path = save(Toy([1.0]), tmp_path / "model.json")
    save(Toy([2.0, 3.0]), path)
    assert np.array_equal(load(path).weights, [2.0, 3.0])


def test_save_into_a_missing_folder_raises_oserror(toy_kind, tmp_path):
    """The target's folder must exist: saving there raises FileNotFoundError."""
    with pytest.raises(FileNotFoundError):
        save(Toy([1.0]), tmp_path / "missing" / "model.json")


# --------------------------------------------------------------------- bad files


def test_missing_file(tmp_path):
    """Loading a file that does not exist names the file."""
    path = tmp_path / "nope.json"
    with pytest.raises(ModelFileError, match="no such model file") as info:
        load(path)
    assert info.value.path == path
    assert isinstance(info.value, CdspError)


def test_truncated_file(toy_kind, tmp_path):
    """A truncated file is reported as invalid JSON, possibly truncated."""
    path = save(Toy(np.arange(10.0)), tmp_path / "model.json")
    path.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    with pytest.raises(ModelFileError, match=r"invalid JSON at line \d+ column \d+.*truncated"):
        load(path)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "the file is empty"),
        (b"\x89PNG\r\n\x1a\n\x00\xff\xfe", "not UTF-8"),
        (b"[1, 2, 3]", "expected a JSON object, got a list"),
        (b"{\"weights\": [1, 2]}", "no 'format' field"),
    ],
)
def test_corrupt_file(tmp_path, content, message):
    """Empty, binary, non-object and header-less files give a clear ModelFileError."""
    path = tmp_path / "model.json"
    path.write_bytes(content)
    with pytest.raises(ModelFileError, match=re.escape(message)):
        load(path)


def test_directory_instead_of_file(tmp_path):
    """A directory is not a model file."""
    with pytest.raises(ModelFileError, match="got a directory"):
        load(tmp_path)


def test_newer_version(toy_kind, tmp_path):
    """A file from a newer cdsp asks the user to upgrade."""
    path = write_document(tmp_path / "model.json", version=3)
    with pytest.raises(ModelFileError) as info:
        load(path)
    assert "written by a newer cdsp (version 3 > 1); upgrade cdsp" in str(info.value)


@pytest.mark.parametrize("version", ["1", 1.0, True, None, 0])
def test_bad_version(toy_kind, tmp_path, version):
    """A version that is not an integer >= 1, or is missing, is refused."""
    path = write_document(tmp_path / "model.json", version=version)
    with pytest.raises(ModelFileError, match="version"):
        load(path)


def test_wrong_format(tmp_path):
    """Another program's JSON says what format was expected and what was found."""
    path = write_document(tmp_path / "model.json", format="something-else")
    expected = "expected format 'cdsp-primitive', got 'something-else'"
    with pytest.raises(ModelFileError, match=expected):
        load(path)


@pytest.mark.parametrize("key", ["kind", "model"])
def test_missing_field(toy_kind, tmp_path, key):
    """A header without one of its fields names the missing field."""
    path = write_document(tmp_path / "model.json", **{key: None})
    with pytest.raises(ModelFileError, match=f"missing field.*{key}"):
        load(path)


def test_unknown_kind(tmp_path):
    """An unknown kind lists the kinds this cdsp reads."""
    path = write_document(tmp_path / "model.json", kind="warp-drive")
    with pytest.raises(ModelFileError, match="unknown primitive kind 'warp-drive'.*position"):
        load(path)


def test_model_data_rejected_by_its_class(toy_kind, tmp_path):
    """Model data missing a key is a ModelFileError naming the key, not a KeyError."""
    path = write_document(tmp_path / "model.json", model={"bias": 1.0})
    with pytest.raises(ModelFileError, match="invalid toy model data: missing key 'weights'"):
        load(path)


def test_position_model_missing_data(tmp_path):
    """A position file whose model is empty is refused with a ModelFileError."""
    path = write_document(tmp_path / "model.json", kind="position", model={})
    with pytest.raises(ModelFileError, match="invalid position model data"):
        load(path)


@pytest.mark.parametrize(
    ("value", "where"),
    [({"a": {1, 2}}, "model.a"), ({"a": [np.array(["x"])]}, "model.a[0]"), ({"a": {3: 1.0}}, "model.a")],
    ids=["a set", "an array of strings", "a key that is no string"],
)
def test_a_value_json_cannot_hold_is_a_parameter_error(value, where):
    """to_jsonable refuses what JSON cannot hold with a CdspError naming where it is (was a TypeError)."""
    with pytest.raises(ParameterError, match=re.escape(f"{where}: ")):
        to_jsonable(value)
