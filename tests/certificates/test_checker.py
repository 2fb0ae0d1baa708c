"""Tests of cdsp.certificates.checker: one check of every stored number, on fit and on load.

Each broken file below is a real model file with one condition broken the way an edit or a
corruption would; every one is refused by cdsp.io.load with ModelFileError naming the file and
the condition. The rollout tests cover the explicit-Euler step limit (sub-steps) and divergence.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

import cdsp
from cdsp.certificates import euler
from cdsp.cli import main
from cdsp.exceptions import (
    CertificateError,
    ModelFileError,
    ParameterError,
    RolloutError,
)
from cdsp.primitives.position import PositionPrimitive
from tests.certificates.certificate_models import read_model, save_models, write_model


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return save_models(tmp_path_factory.mktemp("models"))


def broken(files, tmp_path, kind, edit):
    """A copy of the ``kind`` file with ``edit(model)`` applied."""
    document = read_model(files[kind])
    edit(document["model"])
    return write_model(document, tmp_path / f"broken-{kind}.json")


def assert_refused(path, match):
    with pytest.raises(ModelFileError, match=match) as caught:
        cdsp.load(path)
    assert str(path) in str(caught.value)
    return caught.value


def negate_metric(model):
    model["metric"] = (-np.asarray(model["metric"])).tolist()
    model["a"] = (-np.asarray(model["a"])).tolist()  # the old check (the LMIs alone) still passed


def unstable_with_negative_rate(model):
    # A_k + 2 gamma I with rate -3 gamma keeps A^T M + M A + gamma M unchanged (the old check passed)
    gamma = model["gamma"]
    model["a"] = (np.asarray(model["a"]) + 2 * gamma * np.eye(2)).tolist()
    model["gamma"] = -3 * gamma


def singular_metric(model):
    m = np.asarray(model["metric"])
    w, v = np.linalg.eigh(m)
    model["metric"] = (w[-1] * np.outer(v[:, -1], v[:, -1])).tolist()


def asymmetric_metric(model):
    m = np.asarray(model["metric"])
    m[0, 1] += 0.05 * np.abs(m).max()
    model["metric"] = m.tolist()


@pytest.mark.parametrize("edit, match", [
    (negate_metric, r"M positive definite"),
    (unstable_with_negative_rate, r"gamma > 0"),
    (lambda m: m.update(gamma=0.0), r"gamma > 0"),
    (lambda m: m["metric"][0].__setitem__(0, float("nan")), r"M finite"),
    (singular_metric, r"M positive definite"),
    (asymmetric_metric, r"M symmetric"),
    (lambda m: m.update(b=(np.asarray(m["b"]) + 0.1).tolist()), r"b = 0"),
    (lambda m: m["info"].update(lmi_max_eig=m["info"]["lmi_max_eig"] * 10), r"stated margin"),
    (lambda m: m["mixture"]["covariances"][0][0].__setitem__(1, 7.0), r"covariances must be symmetric"),
    (lambda m: m["mixture"].update(priors=[1.5, -0.5]), r"priors must be"),
    (lambda m: m.update(goal=[0.0, float("inf")]), r"goal contains NaN or inf"),
    (lambda m: m.update(time_scale=-1.0), r"scales must be positive"),
], ids=["negated M", "gamma < 0", "gamma = 0", "NaN in M", "singular M", "non-symmetric M", "b != 0",
        "stated margin", "non-symmetric covariance", "negative prior", "inf goal", "negative T"])  # fmt: skip
def test_a_broken_constant_metric_file_is_refused(files, tmp_path, edit, match):
    error = assert_refused(broken(files, tmp_path, "cdsp", edit), match)
    assert "contraction check failed" in str(error) or "invalid position model data" in str(error)


def test_the_refusal_is_a_certificate_error_naming_the_condition(files):
    model = cdsp.load(files["cdsp"])
    with pytest.raises(CertificateError) as caught:
        PositionPrimitive(goal=model.goal, length_scale=model.length_scale, time_scale=model.time_scale,
                          mixture=model.mixture, a=-model.a, metric=-model.metric, gamma=model.gamma)  # fmt: skip
    assert caught.value.condition == "M positive definite"


def test_certified_means_the_check_passed(files):
    for kind in ("cdsp", "cdsp-traj", "seds", "cdsp-sd", "orientation", "pose"):
        assert cdsp.load(files[kind]).certified, kind
    gmr = cdsp.load(files["gmr"])
    assert not gmr.certified and gmr.certificate is None and gmr.certified_margin is None


def test_a_gmr_file_needs_finite_numbers(files, tmp_path):
    assert_refused(broken(files, tmp_path, "gmr", lambda m: m["b"][0].__setitem__(0, float("nan"))), r"b contains NaN")


def test_cdsp_info_never_says_holds_for_an_uncertified_model(files, capsys):
    assert main(["info", str(files["gmr"])]) == 0
    out = capsys.readouterr().out
    assert "holds" not in out and "carries no contraction certificate" in out
    assert main(["info", str(files["cdsp"])]) == 0
    assert "contraction certificate holds" in capsys.readouterr().out


def test_cdsp_info_refuses_a_negated_metric_instead_of_saying_holds(files, tmp_path, capsys):
    path = broken(files, tmp_path, "cdsp", negate_metric)
    assert main(["info", str(path)]) == 2
    out, err = capsys.readouterr()
    assert "holds" not in out and "M positive definite" in err and str(path) in err


# --- cdsp-sd ---------------------------------------------------------------------------------


def enlarge_box(model):
    box = model["region"]["box"]
    size = np.subtract(box["upper"], box["lower"])
    box["lower"] = (np.asarray(box["lower"]) - size).tolist()
    box["upper"] = (np.asarray(box["upper"]) + size).tolist()


@pytest.mark.parametrize("edit, match", [
    (enlarge_box, r"stored region re-verified"),
    (lambda m: m["region"].update(level=m["region"]["level"] * 1.5), r"stored region re-verified"),
    (lambda m: m["region"].update(margin=m["region"]["margin"] * 2), r"stored region re-verified"),
    (lambda m: m["region"].update(per_axis=4), r"check grid"),
    (lambda m: m["metrics"].__setitem__(0, (-np.asarray(m["metrics"][0])).tolist()), r"M_0 positive definite"),
    (lambda m: m.update(gamma=-1.0), r"gamma > 0"),
    (lambda m: m["metric_mixture"]["means"][0].__setitem__(0, float("nan")), r"NaN or inf"),
], ids=["enlarged box", "raised level", "edited margin", "coarse grid", "negated M_0", "gamma < 0",
        "NaN in the metric mixture"])  # fmt: skip
def test_a_broken_state_dependent_file_is_refused(files, tmp_path, edit, match):
    assert_refused(broken(files, tmp_path, "cdsp-sd", edit), match)


# --- cdsp-sd with a global region (a constant-metric candidate selected) -----------------------


@pytest.fixture(scope="module")
def global_sd_file(tmp_path_factory):
    """A cdsp-sd model whose selected candidate is a constant metric (no convex steps): a global region."""
    from tests.certificates.certificate_models import FAST, SD_FAST
    from tests.conftest import spiral_demonstrations

    model = cdsp.fit(spiral_demonstrations(2, n_samples=120), method="cdsp-sd",
                     sd_options={**SD_FAST, "convex_steps": 0}, **FAST)  # fmt: skip
    assert model.certified_region.is_global
    return cdsp.save(model, tmp_path_factory.mktemp("global") / "cdsp-sd-global.json")


def broken_global(path, tmp_path, edit):
    document = read_model(path)
    edit(document["model"])
    return write_model(document, tmp_path / "broken-global.json")


def test_a_global_region_round_trips_and_holds_every_state(global_sd_file):
    model = cdsp.load(global_sd_file)
    region = model.certified_region
    assert region.is_global and region.level == np.inf and model.certified
    far = model.goal + 1e6 * np.ones((3, 2))
    assert np.all(model.in_certified_region(far))
    assert model.certificate.conditions[-2] == "A_k^T M + M A_k + gamma M < 0 for every k"
    assert read_model(global_sd_file)["model"]["region"]["level"] is None


def unequal_metrics(model):
    m = np.asarray(model["metrics"])
    m[1] = 1.5 * m[1]  # still symmetric positive definite: only "one constant metric" fails
    model["metrics"] = m.tolist()


def unstable_field(model):
    model["a"] = (np.asarray(model["a"]) + 5.0 * np.eye(2)).tolist()


@pytest.mark.parametrize("edit, match", [
    (unequal_metrics, r"one constant metric"),
    (unstable_field, r"A_k\^T M \+ M A_k \+ gamma M < 0"),
    (lambda m: m["region"].update(margin=m["region"]["margin"] * 2), r"stored region re-verified"),
    (lambda m: m["region"].update(lipschitz_margin=m["region"]["lipschitz_margin"] * 3), r"stored region re-verified"),
    (lambda m: m["region"].update(scope="everywhere"), r"scope 'everywhere'"),
    (lambda m: m["region"].update(scope="box"), r"numeric level"),
], ids=["unequal M_j", "unstable A", "edited margin", "edited lipschitz margin", "unknown scope",
        "box without a level"])  # fmt: skip
def test_a_broken_global_region_file_is_refused(global_sd_file, tmp_path, edit, match):
    assert_refused(broken_global(global_sd_file, tmp_path, edit), match)


def test_a_box_region_claimed_global_is_refused(files, tmp_path):
    """A state-dependent model (M_j differ) edited to claim a global region: the M_j are compared."""
    path = broken(files, tmp_path, "cdsp-sd", lambda m: m["region"].update(scope="global", level=None))
    assert_refused(path, r"one constant metric|A_k\^T M \+ M A_k")


# --- orientation, pose, time laws -------------------------------------------------------------


def test_an_orientation_file_with_a_broken_field_is_refused(files, tmp_path):
    assert_refused(broken(files, tmp_path, "orientation", lambda m: negate_metric(m["field"]["model"])),
                   r"M positive definite")  # fmt: skip


@pytest.mark.parametrize("part, edit, match", [
    ("position", lambda m: negate_metric(m["position"]["model"]), r"M positive definite"),
    ("orientation", lambda m: m["orientation"]["field"]["model"].update(gamma=0.0), r"gamma > 0"),
])  # fmt: skip
def test_a_pose_file_with_one_broken_part_is_refused(files, tmp_path, part, edit, match):
    assert_refused(broken(files, tmp_path, "pose", edit), match)


def set_law(where, **values):
    def edit(model):
        law = where(model)
        law.update(values)

    return edit


@pytest.mark.parametrize("edit, match", [
    (set_law(lambda m: m["time_law"], rho_max=1e4), r"rho_max"),
    (set_law(lambda m: m["time_law"], rho_min=0.0), r"rho_min"),
    (set_law(lambda m: m["time_law"], rho_min=2.0), r"rho_min"),
    (set_law(lambda m: m["time_law"], duration=1e9), r"duration"),
    (set_law(lambda m: m["time_law"], gain=-1.0), r"gain"),
    (set_law(lambda m: m["time_law"], nominal_starts=[[1e6, 0.0, 0.0]]), r"nominal starts"),
], ids=["rho_max above 1e3", "rho_min 0", "rho_min above 1", "duration", "negative gain", "far nominal start"])  # fmt: skip
def test_a_time_law_with_out_of_bounds_stored_bounds_is_refused(files, tmp_path, edit, match):
    assert_refused(broken(files, tmp_path, "orientation", edit), match)


def test_a_position_time_law_out_of_bounds_is_refused(files, tmp_path):
    assert_refused(broken(files, tmp_path, "cdsp-timed", set_law(lambda m: m["time_law"], rho_max=2e3)), r"rho_max")


# --- malformed documents ------------------------------------------------------------------------


def test_a_deeply_nested_document_is_a_model_file_error(tmp_path):
    path = tmp_path / "deep.json"
    path.write_text('{"format": "cdsp-primitive", "version": 1, "kind": "position", "model": '
                    + "[" * 200_000 + "]" * 200_000 + "}")  # fmt: skip
    assert_refused(path, "nested too deeply")


def test_a_deeply_nested_cli_argument_gives_no_traceback(tmp_path, capsys):
    path = tmp_path / "deep.json"
    path.write_text('{"format": "cdsp-primitive", "version": 1, "kind": "position", "model": {"a": '
                    + "[" * 200_000 + "]" * 200_000 + "}}")  # fmt: skip
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert "nested too deeply" in err and "Traceback" not in err


@pytest.mark.parametrize("edit, match", [
    (lambda m: m.update(time_law="fast"), r"invalid position model data"),
    (lambda m: m.update(mixture=[1, 2]), r"invalid position model data"),
    (lambda m: m.update(a={"k": 1}), r"invalid position model data"),
    (lambda m: m.update(gamma=[1.0]), r"invalid position model data"),
], ids=["time law a string", "mixture a list", "a an object", "gamma a list"])  # fmt: skip
def test_any_malformed_model_data_is_a_model_file_error(files, tmp_path, edit, match):
    assert_refused(broken(files, tmp_path, "cdsp-timed", edit), match)


def test_a_key_given_twice_is_refused(files, tmp_path):
    text = files["cdsp"].read_text()
    path = tmp_path / "twice.json"
    path.write_text(text.replace('"gamma": ', '"gamma": -1.0, "gamma": ', 1))
    assert_refused(path, r"'gamma' appears twice")


# --- rollouts: the explicit-Euler step limit and divergence ----------------------------------------


def test_a_huge_dt_is_sub_stepped_to_the_same_path_at_the_requested_dt(files):
    model = cdsp.load(files["cdsp"])
    limit = model.euler_dt_limit
    assert 0 < limit < model.time_scale
    start = model.goal + np.array([model.length_scale, 0.0])
    n = 40
    coarse = model.rollout(start, n * limit, n_steps=30)
    fine = model.rollout(start, limit, n_steps=30 * n)
    assert coarse.converged and np.all(np.isfinite(coarse.x))
    np.testing.assert_allclose(coarse.t, n * limit * np.arange(31))
    np.testing.assert_allclose(coarse.x, fine.x[::n], rtol=0, atol=1e-9 * model.length_scale)


def test_the_generalised_distance_decreases_at_every_step_under_the_limit(files):
    model = cdsp.load(files["cdsp"])
    starts = model.goal + np.random.default_rng(0).normal(size=(20, 2)) * model.length_scale
    run = model.rollout(starts, 7.3 * model.euler_dt_limit, n_steps=200)
    z = run.x - model.goal
    v = np.einsum("mpi,ij,mpj->mp", z, model.metric, z)
    assert np.all(np.diff(v, axis=0) < 0)


def test_a_time_law_is_sub_stepped_consistently(files):
    """The law runs on the sub-steps' clock: a coarse timed run is the fine one sampled."""
    model = cdsp.load(files["cdsp-timed"])
    assert model.time_law is not None
    start = model.goal + np.array([0.0, model.length_scale])
    n, limit = 8, model.euler_dt_limit
    assert model.substeps(n * limit) == n and model.substeps(limit) == 1
    steps = int(2 * model.time_law.duration / (n * limit)) + 1  # beyond the law's end
    coarse = model.rollout(start, n * limit, n_steps=steps)
    fine = model.rollout(start, limit, n_steps=steps * n)
    np.testing.assert_allclose(coarse.x, fine.x[::n], rtol=0, atol=1e-9 * model.length_scale)
    np.testing.assert_allclose(coarse.velocity, fine.velocity[::n], rtol=0, atol=1e-9 * model.length_scale)


def test_an_orientation_rollout_with_a_huge_dt_converges(files):
    model = cdsp.load(files["orientation"])
    dt = 50 * model.field.euler_dt_limit
    run = model.rollout(cdsp.spaces.quaternion.from_rotation_vector([0.0, 0.0, 1.0]), dt, until_converged=True, max_steps=2000)
    assert run.converged and np.all(np.isfinite(run.q))


def test_a_pose_rollout_with_a_huge_dt_converges(files):
    model = cdsp.load(files["pose"])
    dt = 30 * max(model.position.euler_dt_limit, model.orientation.field.euler_dt_limit)
    run = model.rollout(model.goal_position + 0.2, cdsp.spaces.quaternion.IDENTITY, dt, until_converged=True, max_steps=5000)
    assert run.converged


def test_a_dt_far_beyond_the_limit_is_refused_naming_dt(files):
    model = cdsp.load(files["cdsp"])
    with pytest.raises(ParameterError, match=r"dt = .* explicit-Euler step limit"):
        model.rollout(model.goal + 1.0, 1e5 * model.euler_dt_limit, n_steps=3)


def test_cli_rollout_with_dt_100_converges_or_names_dt(files, tmp_path, capsys):
    csv = tmp_path / "path.csv"
    model = cdsp.load(files["cdsp"])
    start = ",".join(str(v) for v in model.goal + model.length_scale * np.array([0.6, -0.3]))
    code = main(["rollout", str(files["cdsp"]), f"--start={start}", "--dt", "100", "-o", str(csv)])
    out, err = capsys.readouterr()
    if code == 2:
        assert "--dt" in err
    else:
        assert code == 0, err
        rows = np.loadtxt(csv, delimiter=",", skiprows=1)
        assert np.all(np.isfinite(rows)) and np.linalg.norm(rows[-1, 1:] - model.goal) < 1e-3 * model.length_scale
    assert main(["rollout", str(files["cdsp"]), f"--start={start}", "--dt", "1e9", "-o", str(csv)]) == 2
    assert "--dt" in capsys.readouterr().err


class _Flipped(PositionPrimitive):
    """A certified model whose rollout uses the opposite field: a divergence the checks did not see."""

    def field_velocity(self, x, goal):
        return -super().field_velocity(x, goal)


def test_a_diverging_certified_rollout_is_an_error(files):
    model = cdsp.load(files["cdsp"])
    flipped = copy.copy(model)
    flipped.__class__ = _Flipped
    assert flipped.certified
    with pytest.raises(RolloutError, match="diverged"):
        flipped.rollout(model.goal + 1.0, model.euler_dt_limit, n_steps=100_000)


def test_a_diverging_uncertified_rollout_stops_unconverged(files):
    model = cdsp.load(files["gmr"])
    flipped = copy.copy(model)
    flipped.__class__ = _Flipped
    run = flipped.rollout(model.goal + 1.0, model.euler_dt_limit, n_steps=100_000)
    assert not run.converged and len(run.t) < 100_001 and np.all(np.isfinite(run.x))


def test_the_euler_limit_of_a_constant_metric_is_the_largest_non_expanding_step():
    a = np.array([[[-1.0, 5.0], [-5.0, -1.0]]])
    metric = np.eye(2)
    h = euler.euler_step_limit(a, metric) / euler.EULER_SAFETY
    # |1 + h lambda| = 1 for lambda = -1 +- 5i at h = 2 / 26
    assert h == pytest.approx(2.0 / 26.0)
    for step, grows in ((0.99 * h, False), (1.01 * h, True)):
        norm = np.linalg.norm(np.eye(2) + step * a[0], 2)
        assert (norm > 1) == grows


def test_saved_files_still_round_trip(files):
    for kind, path in files.items():
        model = cdsp.load(path)
        again = cdsp.load(cdsp.save(model, path.with_name(f"again-{kind}.json")))
        assert json.loads(path.read_text())["model"] == json.loads(path.with_name(f"again-{kind}.json").read_text())["model"]
        assert again.certified == model.certified


# --- cdsp-warp -------------------------------------------------------------------------------


def overstated_warp_margin(warp: dict) -> float:
    """A stated margin just above the file's least step margin (what the fit's pursuit steps really have)."""
    from cdsp.data.warp import GaussianWarp

    margins = GaussianWarp.from_dict(warp, len(warp["centres"][0])).step_margins()
    return float(margins.min() + 0.5 * (1.0 - margins.min()))


def widen_step(model):
    """Step 0's translation made so long that its Jacobian can become singular."""
    warp = model["warp"]
    rho = warp["radii"][0]
    v = np.asarray(warp["vectors"][0])
    warp["vectors"][0] = (v / np.linalg.norm(v) * 1.2 * rho / np.sqrt(2.0) * np.exp(0.5)).tolist()


@pytest.mark.parametrize("edit, match", [
    (widen_step, r"warp invertibility"),
    (lambda m: m["warp"]["radii"].__setitem__(1, -m["warp"]["radii"][1]), r"warp radii > 0"),
    (lambda m: m["warp"]["radii"].__setitem__(2, 0.0), r"warp radii > 0"),
    (lambda m: m["warp"]["centres"][0].__setitem__(0, float("nan")), r"warp steps finite"),
    (lambda m: m["warp"]["vectors"][3].__setitem__(1, float("inf")), r"warp steps finite"),
    (lambda m: m["info"].update(warp_margin=overstated_warp_margin(m["warp"])), r"stated warp margin"),
    (lambda m: negate_metric(m["latent"]), r"M positive definite"),
    (lambda m: m["latent"].update(gamma=0.0), r"gamma > 0"),
    (lambda m: m["latent"].update(a=(np.asarray(m["latent"]["a"]) + 50.0 * np.eye(2)).tolist()), r"A_k\^T M"),
    (lambda m: m["latent"]["info"].update(lmi_max_eig=m["latent"]["info"]["lmi_max_eig"] * 10), r"stated margin"),
    (lambda m: m["latent"].update(method="gmr"), r"latent field certified"),
    (lambda m: m.update(method="cdsp"), r"method 'cdsp-warp'"),
    (lambda m: m["warp"].update(radii=m["warp"]["radii"][:-1]), r"radii of shape"),
], ids=["step too long", "negative radius", "zero radius", "NaN centre", "inf vector", "stated warp margin",
        "negated latent M", "latent gamma = 0", "latent LMIs broken", "latent stated margin", "latent gmr",
        "method", "missing radius"])  # fmt: skip
def test_a_broken_warped_file_is_refused(files, tmp_path, edit, match):
    assert_refused(broken(files, tmp_path, "cdsp-warp", edit), match)


def test_a_warped_file_loads_certified_with_its_field_unchanged(files):
    model = cdsp.load(files["cdsp-warp"])
    assert model.certified and model.warp.n_steps > 0 and model.certificate.warp_margin >= 0.1 - 1e-12
    again = cdsp.load(cdsp.save(model, files["cdsp-warp"].with_name("again.json")))
    x = model.goal + model.length_scale * np.random.default_rng(0).uniform(-2, 2, size=(50, 2))
    assert np.array_equal(again.velocity(x), model.velocity(x))
