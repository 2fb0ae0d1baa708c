"""Tests of the certificate value objects and the one checker that computes them."""

import dataclasses

import numpy as np
import pytest

import cdsp
from cdsp.certificates import euler
from cdsp.certificates.checker import certify
from cdsp.certificates.constant_metric import (
    ConstantMetricCertificate,
    check_lmis,
    lmi_tolerance,
)
from cdsp.certificates.contraction import lmi_max_eigenvalue
from cdsp.certificates.pointwise import PointwiseCertificate
from cdsp.certificates.product import ProductCertificate
from cdsp.certificates.time_law_check import check_time_law
from cdsp.exceptions import CertificateError, ParameterError
from cdsp.primitives.orientation import OrientationPrimitive
from cdsp.primitives.pose import PosePrimitive
from cdsp.spaces import quaternion as quat
from cdsp.timing.time_law import TimeLaw
from tests.certificates.certificate_models import FAST, SD_FAST
from tests.primitives.linear_fields import linear


def test_a_constant_metric_certificate_holds_what_the_check_found():
    field = linear(2)
    certificate = field.certificate
    assert isinstance(certificate, ConstantMetricCertificate) and certificate.kind == "constant metric"
    assert certificate.lmi_max_eig == lmi_max_eigenvalue(field.a, field.metric, field.gamma) == field.certified_margin
    assert certificate.margin == certificate.lmi_max_eig < -certificate.tolerance < 0
    assert certificate.tolerance == lmi_tolerance(field.a, field.metric, field.gamma)
    assert not certificate.metric.flags.writeable and certificate.gamma == field.gamma
    assert "A_k^T M + M A_k + gamma M < 0" in certificate.conditions
    with pytest.raises(dataclasses.FrozenInstanceError):
        certificate.lmi_max_eig = -1.0


def test_the_certificate_moves_with_the_goal_and_the_time_law_unchanged():
    field = linear(2)
    law = TimeLaw(level=np.linspace(1.0, 0.0, 11), duration=1.0)
    assert field.with_goal([1.0, 2.0]).certificate is field.certificate
    assert field.with_time_law(law).certificate is field.certificate


def test_check_lmis_refuses_a_field_that_does_not_contract_in_the_metric():
    a = np.array([[[0.1, 0.0], [0.0, -1.0]]])
    with pytest.raises(CertificateError, match=r"A_k\^T M \+ M A_k \+ gamma M < 0") as caught:
        check_lmis(a, np.eye(2), 0.5)
    assert caught.value.worst_eigenvalue > 0
    with pytest.raises(CertificateError, match="gamma > 0"):
        check_lmis(-np.eye(2)[None], np.eye(2), 0.0)


def test_an_uncertified_field_has_no_certificate_but_finite_numbers():
    gmr = linear(2, method="gmr")
    assert certify(gmr) is None and gmr.certificate is None and not gmr.certified and gmr.certified_margin is None
    with pytest.raises(ParameterError, match="NaN or inf"):
        linear(2, goal=[np.nan, 0.0], method="gmr")


@pytest.fixture(scope="module")
def state_dependent(spiral2d):
    return cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_FAST, **FAST)


def test_a_pointwise_certificate_is_the_stored_region_re_verified(state_dependent):
    certificate, region = state_dependent.certificate, state_dependent.certified_region
    assert isinstance(certificate, PointwiseCertificate) and certificate.kind == "state-dependent metric"
    assert certificate.margin == region.margin == state_dependent.certified_margin < 0
    assert (certificate.level, certificate.per_axis) == (region.level, region.per_axis)
    assert certificate.margin == pytest.approx(state_dependent.verify()["margin"], rel=1e-6)
    assert state_dependent.with_goal(state_dependent.goal + 1.0).certificate is certificate
    assert state_dependent.metric is None and state_dependent.euler_dt_limit > 0


def test_a_pose_certificate_holds_both_parts_and_their_worse_margin():
    orientation = OrientationPrimitive(linear(3, rate=5.0), quat.IDENTITY)
    position = linear(3)
    pose = PosePrimitive(position, orientation)
    certificate = pose.certificate
    assert isinstance(certificate, ProductCertificate)
    assert dict(certificate.parts) == {"position": position.certificate, "orientation": orientation.certificate}
    assert certificate.margin == pose.certified_margin == max(position.certified_margin, orientation.certified_margin)
    assert "orientation: gamma > 0" in certificate.conditions
    uncertified = PosePrimitive(linear(3, method="gmr"), orientation)
    assert uncertified.certificate is None and uncertified.certified_margin is None and not uncertified.certified


@pytest.mark.parametrize("law, match", [
    (TimeLaw(level=np.linspace(1.0, 0.0, 11), duration=1e4), "duration"),
    (TimeLaw(level=np.linspace(1.0, 0.0, 11), duration=1.0, nominal_starts=np.ones((2, 3))), "dimension 3"),
    (TimeLaw(level=np.linspace(1.0, 0.0, 11), duration=1.0, nominal_starts=5.0 * np.ones((2, 2))), "length scale"),
])  # fmt: skip
def test_a_time_law_must_fit_its_field(law, match):
    with pytest.raises(ParameterError, match=match):
        check_time_law(law, dim=2, length_scale=1.0, time_scale=1.0)
    with pytest.raises(ParameterError, match=match):
        linear(2).with_time_law(law)


def test_a_time_law_needs_a_constant_metric_certificate():
    with pytest.raises(ParameterError, match="constant metric"):
        linear(2, method="gmr").with_time_law(TimeLaw(level=np.linspace(1.0, 0.0, 11), duration=1.0))


def test_substeps_count_and_refuse_beyond_the_cap():
    assert euler.substeps(0.5, np.inf) == 1
    assert euler.substeps(1.0, 0.25) == 4 and euler.substeps(1.0 + 1e-14, 0.25) == 4
    with pytest.raises(ParameterError, match="explicit-Euler step limit"):
        euler.substeps(euler.MAX_SUBSTEPS * 0.25 * 1.01, 0.25)
    with pytest.raises(ParameterError, match="explicit-Euler step limit"):
        euler.substeps(0.1, 0.0)
