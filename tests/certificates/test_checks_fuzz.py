"""Fuzzing the certificate: mutated model files of every kind are refused or really converge.

Each mutation (seeded numpy RNG) changes one stored number or array of a real model file (a
perturbation, a sign flip, NaN/inf, a huge value), deletes a key or writes one twice. Loading
the file must either raise ModelFileError, or give a model that passes an independent check
written here: for a certified model, from random states of its certified set the generalised
distance decreases along the field, and rollouts from them converge; an uncertified (gmr)
model must say it is uncertified. A load that hands back something diverging fails the test.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import cdsp
from cdsp.exceptions import ModelFileError, ParameterError
from cdsp.spaces import quaternion as quat
from tests.certificates.certificate_models import (
    KINDS,
    position_parts,
    save_models,
    start_states,
)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return save_models(tmp_path_factory.mktemp("fuzz-models"))


# --- mutations ------------------------------------------------------------------------------


def leaves(node, path=()):
    """Paths to every number and every list of numbers (an array) in a JSON tree."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield from leaves(value, path + (key,))
    elif isinstance(node, list):
        if node and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in np.ravel(_flat(node))):
            yield path
        for i, value in enumerate(node):
            if isinstance(value, (dict, list)):
                yield from leaves(value, path + (i,))
    elif isinstance(node, (int, float)) and not isinstance(node, bool):
        yield path


def _flat(node):
    out = []
    stack = [node]
    while stack:
        item = stack.pop()
        if isinstance(item, list):
            stack.extend(item)
        else:
            out.append(item)
    return out or [0.0]


def keys(node, path=()):
    """Paths to every key of every object in a JSON tree."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield path + (key,)
            yield from keys(value, path + (key,))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from keys(value, path + (i,))


def get(node, path):
    for key in path:
        node = node[key]
    return node


def put(node, path, value):
    get(node, path[:-1])[path[-1]] = value


def numeric(value):
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    return array


def mutate_value(value, rng):
    """One random change of a number or array (nested lists), as JSON values."""
    array = numeric(value)
    if array is None:
        return value
    array = array.copy()
    kind = rng.integers(8)
    flat = array.reshape(-1)
    if kind == 0:  # small relative perturbation of everything
        flat *= 1.0 + 1e-3 * rng.normal(size=flat.shape)
    elif kind == 1:  # large relative perturbation
        flat *= 1.0 + 0.5 * rng.normal(size=flat.shape)
    elif kind == 2:  # sign flip of the whole array
        flat *= -1.0
    elif kind == 3 and flat.size:  # sign flip of one entry
        flat[rng.integers(flat.size)] *= -1.0
    elif kind == 4 and flat.size:
        flat[rng.integers(flat.size)] = rng.choice([np.nan, np.inf, -np.inf])
    elif kind == 5 and flat.size:
        flat[rng.integers(flat.size)] = rng.choice([0.0, 1e300, -1e300, 1e-300])
    elif kind == 6:  # additive noise at the array's scale
        flat += 0.1 * (np.abs(flat).max() + 1e-12) * rng.normal(size=flat.shape)
    else:  # scale the whole array
        flat *= float(rng.choice([1e-6, 1e-2, 10.0, 1e6]))
    out = flat.reshape(array.shape).tolist()
    return out


def mutated_text(document, rng):
    """The file's text after one random mutation of its model."""
    document = json.loads(json.dumps(document))
    model = document["model"]
    choice = rng.integers(10)
    if choice < 7:
        # mostly the numbers the model is made of; sometimes its info (which holds the stated margin)
        paths = [path for path in leaves(model) if ("info" in path) == (rng.random() < 0.1)] or list(leaves(model))
        path = paths[rng.integers(len(paths))]
        put(model, path, mutate_value(get(model, path), rng))
        return json.dumps(document)
    paths = list(keys(model))
    path = paths[rng.integers(len(paths))]
    if choice < 9:  # delete a key
        del get(model, path[:-1])[path[-1]]
        return json.dumps(document)
    # write a key twice (with a changed value first)
    key = json.dumps(path[-1])
    value = mutate_value(get(model, path), rng)
    text = json.dumps(document)
    return text.replace(f"{key}: ", f"{key}: {json.dumps(value)}, {key}: ", 1)


# --- the independent check -------------------------------------------------------------------


def assert_distance_decreases(field, states):
    """From each state, the generalised distance falls along the field (not computed by cdsp.certificates)."""
    f = field.velocity(states)
    if hasattr(field, "warp"):  # warped: V(x) = |y - goal|_M^2 in the latent coordinates falls along the field
        step = 1e-6 * field.time_scale
        before = field.generalised_squared_distance(states)
        after = field.generalised_squared_distance(states + step * f)
        assert np.all(after < before)
        assert_distance_decreases(field.latent, field.latent_coordinates(states))
    elif getattr(field, "metric", None) is not None:
        metric = np.asarray(field.metric)
        assert np.linalg.eigvalsh(0.5 * (metric + metric.T)).min() > 0
        e = states - field.goal
        rate = 2.0 * np.einsum("ni,ij,nj->n", e, metric, f)
        assert np.all(rate < 0), rate.max()
    else:  # state-dependent: V(x + s f) < V(x) for a small step s
        step = 1e-6 * field.time_scale
        before = field.generalised_squared_distance(states)
        after = field.generalised_squared_distance(states + step * f)
        assert np.all(after < before)


def usable_dt(dt, *fields):
    """``dt``, or the fields' Euler step limit where ``dt`` is too far beyond it (a refusal, not a divergence)."""
    for field in fields:
        try:
            field.substeps(dt)
        except ParameterError:
            dt = field.euler_dt_limit
    return dt


def assert_converges(model, seed):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a cdsp-sd Euler step may graze its region's boundary
        if hasattr(model, "orientation"):
            x0 = start_states(model.position, 1, seed)[0]
            e0 = start_states(model.orientation.field, 1, seed)[0]
            dt = usable_dt(min(model.position.time_scale, model.orientation.field.time_scale) / 200, model.position,
                           model.orientation.field)  # fmt: skip
            q0 = quat.multiply(model.goal_quaternion, quat.exp(0.5 * e0))
            run = model.rollout(x0, q0, dt, until_converged=True, max_steps=200_000, tol=1e-4 * model.position.length_scale)
            assert run.converged, (run.final_distance, run.final_angle)
        elif hasattr(model, "field"):
            e0 = start_states(model.field, 4, seed)
            q0 = quat.multiply(model.goal[None, :], quat.exp(0.5 * e0))
            run = model.rollout(q0, usable_dt(model.field.time_scale / 200, model.field), until_converged=True,
                                max_steps=200_000)  # fmt: skip
            assert run.converged, run.final_angle
        else:
            x0 = start_states(model, 4, seed)
            run = model.rollout(x0, usable_dt(model.time_scale / 200, model), until_converged=True, max_steps=200_000,
                                tol=1e-4 * model.length_scale)  # fmt: skip
            assert run.converged, run.final_distance


def check_loaded(model, seed):
    parts = position_parts(model)
    if not model.certified:
        assert any(part.method == "gmr" for _, part in parts)
        assert model.certified_margin is None
        return
    for _, part in parts:
        assert part.certified
        assert_distance_decreases(part, start_states(part, 50, seed))
    assert_converges(model, seed)


def fuzz(files, tmp_path, kind, n, seed):
    rng = np.random.default_rng(seed)
    document = json.loads(files[kind].read_text())
    outcomes = {"refused": 0, "loaded": 0}
    for i in range(n):
        path = tmp_path / f"{kind}-{i}.json"
        path.write_text(mutated_text(document, rng))
        try:
            model = cdsp.load(path)
        except ModelFileError:
            outcomes["refused"] += 1
            continue
        outcomes["loaded"] += 1
        check_loaded(model, seed + i)
    return outcomes


@pytest.mark.parametrize("kind", KINDS)
def test_a_few_mutated_files_are_refused_or_converge(files, tmp_path, kind):
    fuzz(files, tmp_path, kind, n=4, seed=11)


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_many_mutated_files_are_refused_or_converge(files, tmp_path, kind):
    outcomes = fuzz(files, tmp_path, kind, n=70, seed=1000)  # 10 kinds x 70 = 700 files
    assert outcomes["refused"] > 0 and outcomes["loaded"] > 0, outcomes


def test_the_unmutated_files_pass_the_independent_check(files):
    for kind in KINDS:
        check_loaded(cdsp.load(files[kind]), 0)
