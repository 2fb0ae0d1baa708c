"""cdsp.export: the generated C agrees with the Python field, its programs converge, bad input is refused.

Every test that builds code needs the system C compiler (the ``c_compiler`` fixture skips
with the reason when there is none).
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import cdsp
from cdsp.exceptions import (
    CdspError,
    CompilerError,
    ExportError,
    ModelFileError,
    ParameterError,
)
from cdsp.export import (
    CompiledLibrary,
    CompiledOrientationField,
    CompiledPoseField,
    CompiledWarpedField,
    compile_primitive,
    compiled_field,
    compiled_primitive,
    export_c,
)
from cdsp.export.manifest import MANIFEST
from cdsp.primitives.warped import WarpedPrimitive
from cdsp.spaces import quaternion as quat

N_STATES = 10_000
RTOL = 1e-12


def relative_error(found: np.ndarray, expected: np.ndarray) -> float:
    """The largest per-state ``|found - expected| / |expected|``."""
    scale = np.maximum(np.linalg.norm(expected, axis=-1), 1e-300)
    return float(np.max(np.linalg.norm(found - expected, axis=-1) / scale))


def random_quaternions(n: int, seed: int) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def positions(primitive, n: int, seed: int) -> np.ndarray:
    """States around the goal: 1.5 times as far as the demonstrations reach (inside the region for cdsp-sd)."""
    if isinstance(primitive, cdsp.StateDependentPrimitive):
        return primitive.sample_certified_region(n, seed=seed)
    rng = np.random.default_rng(seed)
    return primitive.goal + 1.5 * primitive.length_scale * rng.uniform(-1.0, 1.0, (n, primitive.dim))


def csv(values) -> str:
    """Numbers as the programs' options take them: ``a,b,c``, exactly."""
    return ",".join(repr(float(value)) for value in values)


def run(program: Path, *options: str) -> dict[str, str]:
    """Run a generated rollout program; its ``key=value`` words."""
    done = subprocess.run([str(program), *options], capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode in (0, 1), done.stderr
    return dict(word.split("=", 1) for word in done.stdout.split())


# --- the generated field is the Python field ----------------------------------------------


@pytest.mark.parametrize("kind", ["position", "seds", "sd"])
def test_position_fields_match_python_at_10000_states_and_after_a_goal_change(kind, models, libraries):
    primitive, field = cdsp.load(models[kind]), compiled_field(libraries[kind])
    x = positions(primitive, N_STATES, seed=1)
    assert relative_error(field.velocity(x), primitive.velocity(x)) <= RTOL
    new_goal = primitive.goal + np.array([37.5, -12.25])
    moved, compiled_moved = primitive.with_goal(new_goal), field.with_goal(new_goal)  # no new code
    x = x + (new_goal - primitive.goal)
    assert relative_error(compiled_moved.velocity(x), moved.velocity(x)) <= RTOL
    # one state at a time (the control tick's call) gives the same numbers
    for state in x[:50]:
        np.testing.assert_array_equal(compiled_moved.velocity(state), compiled_moved.velocity(state[None])[0])
    assert relative_error(compiled_moved.velocity(x[7]), moved.velocity(x[7])) <= RTOL


def test_the_certified_distance_and_region_of_a_cdsp_sd_model_match_python(models, libraries):
    primitive, field = cdsp.load(models["sd"]), compiled_field(libraries["sd"])
    box = primitive.certified_region.box
    x = box.lower + np.random.default_rng(2).random((N_STATES, 2)) * box.size
    v = np.asarray(primitive.generalised_squared_distance(x))
    np.testing.assert_allclose(field.lyapunov(x), v, rtol=RTOL, atol=0)
    inside = primitive.in_certified_region(x)
    assert 0 < inside.sum() < len(x)
    borderline = np.abs(v - primitive.certified_region.level) <= 1e-9 * primitive.certified_region.level
    np.testing.assert_array_equal(field.in_certified_region(x)[~borderline], inside[~borderline])
    moved = field.with_goal(primitive.goal + 5.0)
    np.testing.assert_array_equal(moved.in_certified_region(x + 5.0)[~borderline], inside[~borderline])


def test_the_constant_metric_distance_matches_python(models, libraries):
    primitive, field = cdsp.load(models["position"]), compiled_field(libraries["position"])
    x = positions(primitive, 1000, seed=3)
    e = x - primitive.goal
    np.testing.assert_allclose(field.lyapunov(x), np.einsum("ni,ij,nj->n", e, primitive.metric, e), rtol=1e-13)


def test_the_orientation_twist_matches_python_at_10000_states_and_after_a_goal_change(models, libraries):
    primitive = cdsp.load(models["orientation"])
    field = compiled_field(libraries["orientation"])
    assert isinstance(field, CompiledOrientationField)
    q = random_quaternions(N_STATES, seed=4)  # every orientation, up to pi from the goal
    assert relative_error(field.angular_velocity(q), primitive.angular_velocity(q)) <= RTOL
    goal = random_quaternions(1, seed=5)[0]
    turned, compiled_turned = primitive.with_goal(goal), field.with_goal(goal)
    assert relative_error(compiled_turned.angular_velocity(q), turned.angular_velocity(q)) <= RTOL
    # near the goal too (the small-angle branches of the logarithm and the left Jacobian)
    near = quat.multiply(goal, quat.from_rotation_vector(np.random.default_rng(6).normal(size=(1000, 3)) * 1e-7))
    assert relative_error(compiled_turned.angular_velocity(near), turned.angular_velocity(near)) <= 1e-9
    # the one-quaternion path of the tick, against the Python one-quaternion path
    for state in q[:20]:
        assert relative_error(compiled_turned.angular_velocity(state), turned.angular_velocity(state)) <= RTOL
    e = primitive.tangent(q[:1000])
    assert relative_error(field.tangent_velocity(e), primitive.field.velocity(e)) <= RTOL


def test_the_pose_twist_matches_python_at_10000_states_and_after_a_goal_change(models, libraries):
    pose = cdsp.load(models["pose"])
    field = compiled_field(libraries["pose"])
    assert isinstance(field, CompiledPoseField)
    x = pose.goal_position + 0.45 * np.random.default_rng(7).uniform(-1.0, 1.0, (N_STATES, 3))
    q = random_quaternions(N_STATES, seed=8)
    library = libraries["pose"]
    for goal_x, goal_q in [(pose.goal_position, pose.goal_quaternion), (pose.goal_position + [0.1, -0.2, 0.05], q[-1])]:
        moved = pose.with_goal(goal_x, goal_q)
        v, omega = library.evaluate("twist", x, q, goal_x=goal_x, goal_q=goal_q)
        assert relative_error(v, moved.position.velocity(x)) <= RTOL
        assert relative_error(omega, moved.orientation.angular_velocity(q)) <= RTOL
        one = field.with_goal(goal_x, goal_q)
        for i in range(10):
            v_i, omega_i = one.twist(x[i], q[i])
            np.testing.assert_array_equal(v_i, v[i])
            np.testing.assert_array_equal(omega_i, omega[i])


def test_the_warped_field_matches_python_at_10000_states_and_after_a_goal_change(models, libraries):
    """cdsp-warp: J_phi^-1 f(y), V = |y - goal|_M^2, y(x), the latent field and x(y) (phi^-1), as the Python model computes them."""
    primitive, field = cdsp.load(models["warp"]), compiled_field(libraries["warp"])
    assert isinstance(field, CompiledWarpedField) and isinstance(primitive, WarpedPrimitive)
    for goal in (primitive.goal, primitive.goal + np.array([37.5, -12.25])):
        moved, compiled = primitive.with_goal(goal), field.with_goal(goal)  # no new code
        x = positions(moved, N_STATES, seed=13)
        assert relative_error(compiled.velocity(x), moved.velocity(x)) <= RTOL
        np.testing.assert_allclose(compiled.lyapunov(x), moved.generalised_squared_distance(x), rtol=RTOL, atol=0)
        y = moved.latent_coordinates(x)
        assert relative_error(compiled.latent_coordinates(x) - goal, y - goal) <= RTOL
        assert relative_error(compiled.latent_velocity(y), moved.latent.velocity(y)) <= RTOL
        # phi^-1 by the loop until converged: the Python chart's inverse, and x itself, at every state
        # (some states need more than 8 Newton iterations on a step: the conftest's warp)
        assert relative_error(compiled.state(y) - goal, moved._chart.from_field(y, goal) - goal) <= RTOL
        assert relative_error(compiled.state(y) - goal, x - goal) <= 1e-11
        for state in x[:20]:  # one state at a time (a control tick's call) gives the same numbers
            np.testing.assert_array_equal(compiled.velocity(state), compiled.velocity(state[None])[0])


@pytest.mark.parametrize("kind", ["position", "sd", "warp", "orientation", "pose"])
def test_the_jacobians_match_finite_differences_of_the_python_field(kind, models, libraries):
    primitive, field = cdsp.load(models[kind]), compiled_field(libraries[kind])
    h = 1e-6
    if kind == "pose":
        x, q = primitive.goal_position + [0.1, -0.05, 0.2], random_quaternions(1, seed=9)[0]
        state = np.concatenate([x, q])

        def python(s):
            return np.concatenate(primitive.twist(s[:3], s[3:] / np.linalg.norm(s[3:])))

        jacobian = field.jacobian(x, q)
        # the quaternion rows: the twist of q / |q| (the tangent directions of S^3 agree; the radial one is
        # not defined by the Python field), so compare along directions tangent to the sphere
        tangent = np.eye(7)[:3].tolist() + [np.concatenate([np.zeros(3), quat.multiply(q, [0.0, *axis])]) for axis in np.eye(3)]
    elif kind == "orientation":
        state = random_quaternions(1, seed=10)[0]

        def python(s):
            return primitive.angular_velocity(s / np.linalg.norm(s))

        jacobian = field.jacobian(state)
        tangent = [quat.multiply(state, [0.0, *axis]) for axis in np.eye(3)]
    else:
        state = primitive.goal + 0.3 * primitive.length_scale * np.array([1.0, -0.5])
        python = primitive.velocity
        jacobian = field.jacobian(state)
        tangent = list(np.eye(2))
    for direction in np.asarray(tangent):
        numeric = (python(state + h * direction) - python(state - h * direction)) / (2 * h)
        np.testing.assert_allclose(jacobian @ direction, numeric, rtol=1e-5, atol=1e-7 * np.abs(numeric).max())


# --- the generated files --------------------------------------------------------------------


def test_the_sources_need_no_casadi_runtime(exports):
    """Only the C standard library's headers and the export's own are included; CasADi is not linked."""
    allowed = {"math.h", "stdio.h", "stdlib.h", "string.h", "time.h"}
    for key, folder in exports.items():
        for source in [*folder.glob("*.c"), *folder.glob("*.h")]:
            for header in re.findall(r'#include\s*[<"]([^>"]+)[>"]', source.read_text()):
                assert header in allowed or header.startswith(key), f"{source.name} includes {header}"
        manifest = json.loads((folder / MANIFEST).read_text())
        library = folder / manifest["library"]
        linked = subprocess.run(["ldd", str(library)], capture_output=True, text=True, check=False).stdout
        assert "casadi" not in linked.lower()


def test_the_header_documents_units_frames_goal_certificate_and_hash(models, exports):
    sha = hashlib.sha256(models["position"].read_bytes()).hexdigest()
    header = (exports["position"] / "position.h").read_text()
    primitive = cdsp.load(models["position"])
    assert f"SHA-256 {sha}" in header and f'#define position_MODEL_SHA256 "{sha}"' in header
    assert hashlib.sha256((exports["position"] / "model.json").read_bytes()).hexdigest() == sha
    for text in ("Units and frames", "data units", "run-time parameter", "certificate: constant metric",
                 "A_k^T M + M A_k + gamma M < 0", repr(float(primitive.metric[0, 1])), repr(primitive.rate),
                 "#define position_GOAL {", "#define position_EULER_DT_LIMIT", "position_velocity_jacobian"):  # fmt: skip
        assert text in header, text
    sd_header = (exports["sd"] / "sd.h").read_text()
    sd = cdsp.load(models["sd"])
    region = sd.certified_region
    for text in ("state-dependent metric on a region", f"{region.per_axis}^2 cells", "certified region",
                 repr(float(region.level)), "sd_region", "NO", "guarantee"):  # fmt: skip
        assert text in sd_header, text
    orientation_header = (exports["orientation"] / "orientation.h").read_text()
    for text in ("(w, x, y, z)", "world frame", "exponential map", "rad/s", "Timing"):
        assert text in orientation_header, text
    pose_header = (exports["pose"] / "pose.h").read_text()
    assert "Position part" in pose_header and "Orientation field" in pose_header and "pose_twist_packed" in pose_header
    warp = cdsp.load(models["warp"])
    warp_header = (exports["warp"] / "warp.h").read_text()
    for text in ("position-warp", "certificate: warped constant metric", "J_phi(z)^-1 f_latent(y)",
                 f"m = {warp.warp.n_steps} steps", f"the least is {warp.certificate.warp_margin:.6g}",
                 repr(float(warp.metric[0, 1])), "A_k^T M + M A_k + gamma M < 0", "warp_lyapunov gives V = |y - goal|_M^2",
                 "warp_state(const double *y, const double *goal, double *x)", "every warp step's invertibility margin >= 0.001"):  # fmt: skip
        assert text in warp_header, text


def test_the_manifest_records_every_file_with_its_hash(exports):
    folder = exports["pose"]
    manifest = json.loads((folder / MANIFEST).read_text())
    assert manifest["kind"] == "pose" and manifest["certified"] is True
    assert set(manifest["files"]) == {p.name for p in folder.iterdir()} - {MANIFEST}
    for name, digest in manifest["files"].items():
        assert hashlib.sha256((folder / name).read_bytes()).hexdigest() == digest
    assert {e["name"] for e in manifest["entry_points"]} >= {"twist", "twist_jacobian", "position_velocity",
                                                             "orientation_angular_velocity"}  # fmt: skip


# --- the C programs -------------------------------------------------------------------------


def test_the_c_rollout_converges_and_takes_the_python_rollouts_steps(models, exports):
    """Same Euler rule, same sub-steps: the C program's path is the Python rollout's, to rounding."""
    primitive = cdsp.load(models["position"])
    program = exports["position"] / "position_rollout"
    start, goal = primitive.goal + [80.0, -60.0], primitive.goal + [4.0, 2.5]
    dt = 3.0 * primitive.euler_dt_limit  # three sub-steps per step
    words = run(program, "--start", csv(start), "--goal", csv(goal), "--dt", repr(dt))
    expected = primitive.with_goal(goal).rollout(start, dt, until_converged=True)
    assert words["converged"] == "1" and expected.converged
    assert int(words["substeps"]) == primitive.substeps(dt) == 3
    assert int(words["steps"]) == len(expected.t) - 1
    final = np.array([float(v) for v in words["x"].split(",")])
    np.testing.assert_allclose(final, expected.x[-1], rtol=0, atol=1e-9 * primitive.length_scale)
    assert float(words["final_distance"]) <= 1e-6 * primitive.length_scale


def test_the_c_rollout_of_a_warped_model_takes_the_python_rollouts_steps(models, exports):
    """Euler steps on the latent coordinates, the states mapped back by phi^-1: the Python rollout's path, to rounding."""
    primitive = cdsp.load(models["warp"])
    program = exports["warp"] / "warp_rollout"
    start, goal = primitive.goal + primitive.length_scale * np.array([0.9, -0.7]), primitive.goal + [4.0, 2.5]
    dt = 3.0 * primitive.euler_dt_limit
    words = run(program, "--start", csv(start), "--goal", csv(goal), "--dt", repr(dt))
    expected = primitive.with_goal(goal).rollout(start, dt, until_converged=True)
    assert words["converged"] == "1" and expected.converged and int(words["substeps"]) == 3
    assert int(words["steps"]) == len(expected.t) - 1
    final = np.array([float(v) for v in words["x"].split(",")])
    np.testing.assert_allclose(final, expected.x[-1], rtol=0, atol=1e-9 * primitive.length_scale)
    assert run(program)["converged"] == "1"  # from its default start


def test_the_c_rollout_of_a_cdsp_sd_model_converges_from_its_default_start(exports):
    words = run(exports["sd"] / "sd_rollout")
    assert words["converged"] == "1"


def test_an_orientation_rollout_in_c_stays_unit_and_converges(exports):
    program = exports["orientation"] / "orientation_rollout"
    goal = random_quaternions(1, seed=11)[0]
    start = quat.multiply(goal, quat.from_rotation_vector([2.0, -1.0, 0.5]))  # 2.3 rad from the goal
    words = run(program, "--start-q", csv(start), "--goal-q", csv(goal),
                "--dt", "0.01", "--angle-tol", "1e-6")  # fmt: skip
    assert words["converged"] == "1", words
    assert float(words["max_norm_error"]) <= 1e-12
    final = np.array([float(v) for v in words["q"].split(",")])
    assert abs(np.linalg.norm(final) - 1.0) <= 1e-12
    assert quat.distance(final, goal) <= 1e-6
    assert int(words["steps"]) > 10  # it moved: the start was far


def test_a_pose_rollout_in_c_converges_from_its_default_start_and_with_another_goal(exports):
    program = exports["pose"] / "pose_rollout"
    words = run(program)
    assert words["converged"] == "1" and float(words["max_norm_error"]) <= 1e-12
    goal_q = random_quaternions(1, seed=12)[0]
    words = run(program, "--goal", "0.1,0.2,0.3", "--goal-q", csv(goal_q))
    assert words["converged"] == "1"
    np.testing.assert_allclose([float(v) for v in words["x"].split(",")], [0.1, 0.2, 0.3], atol=1e-5)


def test_the_program_refuses_bad_options(exports):
    program = exports["orientation"] / "orientation_rollout"
    for options in (["--dt", "-1"], ["--start-q", "1,1,0,0"], ["--bogus", "1"], ["--dt"]):
        done = subprocess.run([str(program), *options], capture_output=True, text=True, timeout=10, check=False)
        assert done.returncode == 2 and "usage" in done.stderr


def test_the_makefile_builds_the_library_and_the_program(models, c_compiler, tmp_path):
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    folder = export_c(models["position"], tmp_path / "sources", build=False)
    assert not list(folder.glob("*.so")) and json.loads((folder / MANIFEST).read_text())["library"] is None
    done = subprocess.run(["make", "-s", f"CC={' '.join(c_compiler)}", "all", "run"], cwd=folder, capture_output=True,
                          text=True, timeout=120, check=False)  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert "converged=1" in done.stdout and (folder / "libposition.so").is_file()


@pytest.mark.slow
def test_cmake_builds_the_library_and_the_program(models, c_compiler, tmp_path):
    if shutil.which("cmake") is None:
        pytest.skip("cmake is not installed")
    folder = export_c(models["pose"], tmp_path / "sources", build=False)
    for command in (["cmake", "-S", ".", "-B", "build", "-DCMAKE_BUILD_TYPE=Release"], ["cmake", "--build", "build"],
                    ["./build/pose_rollout"]):  # fmt: skip
        done = subprocess.run(command, cwd=folder, capture_output=True, text=True, timeout=300, check=False)
        assert done.returncode == 0, done.stdout + done.stderr
    assert "converged=1" in done.stdout


# --- the Python primitive on the compiled field ----------------------------------------------


def test_a_rollout_on_the_compiled_field_is_the_python_rollout(models, libraries):
    """Pushes, goal changes and time laws run in Python; only the field is compiled."""
    primitive = cdsp.load(models["position"])
    compiled = compiled_primitive(libraries["position"], primitive)
    options = dict(n_steps=400, pushes={50: [10.0, -5.0]}, goal_changes={120: [3.0, 4.0]})
    expected, found = primitive.rollout([90.0, 40.0], 0.01, **options), compiled.rollout([90.0, 40.0], 0.01, **options)
    np.testing.assert_allclose(found.x, expected.x, rtol=0, atol=1e-10 * primitive.length_scale)
    pose = cdsp.load(models["pose"])
    compiled_pose = compiled_primitive(libraries["pose"], pose)
    start_q = quat.multiply(pose.goal_quaternion, quat.from_rotation_vector([0.5, 0.2, -0.3]))
    expected, found = (p.rollout(pose.goal_position + [0.2, 0.0, -0.1], start_q, 0.01, n_steps=150)
                       for p in (pose, compiled_pose))  # fmt: skip
    np.testing.assert_allclose(found.position, expected.position, rtol=0, atol=1e-12)
    np.testing.assert_allclose(found.quaternion, expected.quaternion, rtol=0, atol=1e-12)
    orientation = cdsp.load(models["orientation"])
    found = compiled_primitive(libraries["orientation"]).rollout(start_q, 0.01, n_steps=100)
    np.testing.assert_allclose(found.q, orientation.rollout(start_q, 0.01, n_steps=100).q, rtol=0, atol=1e-12)
    warp = cdsp.load(models["warp"])
    compiled_warp = compiled_primitive(libraries["warp"], warp)  # its latent field and its field in x in C
    expected, found = (p.rollout([90.0, 40.0], 0.01, **options) for p in (warp, compiled_warp))
    np.testing.assert_allclose(found.x, expected.x, rtol=0, atol=1e-10 * warp.length_scale)
    np.testing.assert_allclose(found.velocity, expected.velocity, rtol=1e-10, atol=1e-10 * np.abs(expected.velocity).max())


def test_compiled_primitive_refuses_a_library_of_another_model(models, libraries):
    from cdsp.data.gaussian_mixture import GaussianMixture

    mixture = GaussianMixture(priors=np.ones(1), means=np.zeros((1, 2)), covariances=np.eye(2)[None])
    other = cdsp.PositionPrimitive(goal=np.zeros(2), length_scale=100.0, time_scale=2.0, mixture=mixture,
                                   a=-2.0 * np.eye(2)[None], metric=np.eye(2), gamma=2.0, method="cdsp")  # fmt: skip
    with pytest.raises(ExportError, match="another field"):
        compiled_primitive(libraries["position"], other)
    with pytest.raises(ExportError, match="export of a position model"):
        compiled_primitive(libraries["position"], cdsp.load(models["pose"]))


def test_compile_primitive_builds_a_primitive_in_memory(models, c_compiler):
    primitive = cdsp.load(models["seds"])
    library = compile_primitive(primitive.with_goal([1.0, 2.0]))
    field = compiled_field(library)
    np.testing.assert_array_equal(field.goal, [1.0, 2.0])
    assert relative_error(field.velocity([[5.0, 5.0]]), primitive.with_goal([1.0, 2.0]).velocity([[5.0, 5.0]])) <= RTOL
    assert library.directory.is_dir() and library.primitive is not None


# --- bad input --------------------------------------------------------------------------------


def test_an_uncertified_model_is_refused_unless_asked_for(models, c_compiler, tmp_path):
    with pytest.raises(ExportError, match="no contraction certificate") as error:
        export_c(models["gmr"], tmp_path / "gmr")
    assert isinstance(error.value, CdspError) and not (tmp_path / "gmr").exists()
    folder = export_c(models["gmr"], tmp_path / "gmr", allow_uncertified=True)
    assert "certificate: NONE" in (folder / "gmr.h").read_text()
    primitive = cdsp.load(models["gmr"])
    x = positions(primitive, 1000, seed=13)
    assert relative_error(compiled_field(CompiledLibrary(folder)).velocity(x), primitive.velocity(x)) <= RTOL


def test_a_tampered_model_file_is_refused(models, tmp_path):
    document = json.loads(models["position"].read_text())
    document["model"]["a"][0][0][0] = 50.0  # a component that pushes away from the goal
    tampered = tmp_path / "tampered.json"
    tampered.write_text(json.dumps(document))
    with pytest.raises(ModelFileError, match="refused"):
        export_c(tampered, tmp_path / "out", build=False)
    assert not (tmp_path / "out").exists()


def test_a_missing_compiler_is_a_clear_error_and_writes_nothing(models, tmp_path, monkeypatch):
    with pytest.raises(CompilerError, match="was not found on the PATH"):
        export_c(models["position"], tmp_path / "a", compiler="no-such-cc")
    monkeypatch.setenv("CC", "no-such-cc-either")
    with pytest.raises(CompilerError, match=r"from \$CC"):
        export_c(models["position"], tmp_path / "b")
    monkeypatch.delenv("CC")
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(CompilerError, match="no C compiler found"):
        export_c(models["position"], tmp_path / "c")
    assert list(tmp_path.iterdir()) == []


def test_a_failed_build_leaves_an_earlier_export_as_it_was(models, exports, tmp_path):
    folder = shutil.copytree(exports["position"], tmp_path / "position")
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    with pytest.raises(CompilerError, match="compiling the exported code failed"):
        export_c(models["seds"], folder, compiler="false")  # a compiler that always fails
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["position"]  # no temporary folder left
    export_c(models["seds"], folder, name="position")  # a successful run replaces it
    assert json.loads((folder / MANIFEST).read_text())["method"] == "seds"
    assert [p.name for p in tmp_path.iterdir()] == ["position"]


def test_a_folder_of_other_files_is_never_overwritten(models, tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    with pytest.raises(ExportError, match="not a cdsp export"):
        export_c(models["position"], tmp_path / "mine", build=False)
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me"
    (tmp_path / "file").write_text("x")
    with pytest.raises(ExportError, match="this is a file"):
        export_c(models["position"], tmp_path / "file", build=False)


def test_bad_names_and_objects_are_refused(models, tmp_path):
    with pytest.raises(ParameterError, match="C identifier"):
        export_c(models["position"], tmp_path / "x", name="2fast", build=False)
    with pytest.raises(ParameterError, match="expected a cdsp primitive"):
        export_c(object(), tmp_path / "y", build=False)
    assert export_c(models["position"], tmp_path / "3-d model.json", build=False).name == "3-d model.json"
    assert json.loads((tmp_path / "3-d model.json" / MANIFEST).read_text())["name"] == "position"


def test_a_changed_export_is_refused_by_the_loader(models, exports, tmp_path):
    folder = shutil.copytree(exports["position"], tmp_path / "position")
    CompiledLibrary(folder, model=models["position"])  # the right model file
    with pytest.raises(ExportError, match="another model file"):
        CompiledLibrary(folder, model=models["seds"])
    (folder / "model.json").write_text((folder / "model.json").read_text().replace("0", "1", 1))
    with pytest.raises(ExportError, match="changed after the export"):
        CompiledLibrary(folder)
    with pytest.raises(ExportError, match="not a cdsp export folder"):
        CompiledLibrary(tmp_path)
    sources = export_c(models["position"], tmp_path / "sources", build=False)
    with pytest.raises(ExportError, match="no library"):
        CompiledLibrary(sources)


def test_calls_with_wrong_shapes_are_parameter_errors(libraries):
    field = compiled_field(libraries["pose"])
    with pytest.raises(ParameterError, match="twist takes"):
        field.twist([1.0, 2.0], [1.0, 0.0, 0.0, 0.0])
    with pytest.raises(ParameterError, match="goal"):
        libraries["pose"].evaluate("twist", np.zeros(3), [1.0, 0.0, 0.0, 0.0])
    with pytest.raises(ExportError, match="no function"):
        libraries["pose"].evaluate("velocity", np.zeros(3))
    with pytest.raises(ParameterError):
        field.with_goal(quaternion=[2.0, 0.0, 0.0, 0.0])


def test_an_export_made_again_into_the_same_folder_loads_its_new_library(models, c_compiler, tmp_path):
    """The dynamic loader caches libraries by path: each load gets the library it checked."""
    first = CompiledLibrary(export_c(models["position"], tmp_path / "again", name="again"))
    second = CompiledLibrary(export_c(models["sd"], tmp_path / "again", name="again"))
    x = np.array([[50.0, -20.0]])
    position, sd = cdsp.load(models["position"]).velocity(x), cdsp.load(models["sd"]).velocity(x)
    assert relative_error(sd, position) > 1e-6  # two different fields
    assert relative_error(compiled_field(first).velocity(x), position) <= RTOL
    assert relative_error(compiled_field(second).velocity(x), sd) <= RTOL
