"""The contraction certificate: one check of every stored number, run on fit and on load.

Every position field built from numbers (by :func:`cdsp.fit` or by :func:`cdsp.io.load`) goes
through :func:`certify` in its constructor, so "certified" means "this check passed", whatever
the method name says; orientation and pose primitives are certified through their parts. What
is checked (docs/certificate.md says why):

- every stored number is finite (:mod:`cdsp.certificates.numbers`): goal, scales, mixture
  priors/means/covariances, ``A_k``, ``b_k``, metric(s), rate; the goal and the scales L, T within
  their limits; the priors positive and summing to 1, the covariances symmetric positive definite;
- constant metric (``cdsp``, ``seds``; :mod:`cdsp.certificates.constant_metric`): ``b_k = 0``;
  M symmetric positive definite above a floor; ``gamma > 0``; ``A_k^T M + M A_k + gamma M``
  negative definite for every k, beyond rounding, and at least as negative as the value the
  model states it was certified with (``info["lmi_max_eig"]``);
- state-dependent metric (``cdsp-sd``; :mod:`cdsp.certificates.pointwise`): each ``M_j`` as M,
  the metric mixture as the field's, ``gamma > 0``, ``b_k = 0``, a usable region whose stored
  margin, Lipschitz estimate and level the dense re-verification on its grid confirms; or a
  global region: every ``M_j`` one matrix M whose LMIs hold, as for a constant metric.

A ``gmr`` model carries no certificate: its numbers must still be finite, and :func:`certify`
returns None. Failures raise :class:`~cdsp.exceptions.CertificateError` naming the condition;
:func:`cdsp.io.load` turns that into a :class:`~cdsp.exceptions.ModelFileError` naming the file.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from cdsp.certificates.constant_metric import (
    ConstantMetricCertificate,
    check_lmis,
    check_stated_margin,
)
from cdsp.certificates.numbers import (
    check_equilibrium_at_goal,
    check_field_numbers,
    finite_array,
)
from cdsp.certificates.pointwise import PointwiseCertificate, check_pointwise
from cdsp.certificates.product import ProductCertificate
from cdsp.exceptions import ParameterError
from cdsp.methods import method as registered_method

if TYPE_CHECKING:
    from cdsp.primitives.position import PositionPrimitive

#: What a verified field carries.
FieldCertificate = ConstantMetricCertificate | PointwiseCertificate
#: What any primitive carries (a pose: one per part).
Certificate = ConstantMetricCertificate | PointwiseCertificate | ProductCertificate


def certify(field: PositionPrimitive) -> FieldCertificate | None:
    """The whole check of a position field, by the kind of certificate its method carries.

    Returns:
        The certificate that passed, or None for a method without one (``gmr``), whose numbers
        were checked to be finite.

    Raises:
        ParameterError: a malformed number.
        CertificateError: a certificate condition fails (the error names it).
    """
    info = field.info
    check_field_numbers(field.goal, field.length_scale, field.time_scale, field.mixture, field.a, field.b)
    kind = registered_method(field.method).metric
    if kind is None:
        if field.gamma is not None and not np.isfinite(field.gamma):
            raise ParameterError(f"gamma must be finite, got {field.gamma!r}")
        if field.metric is not None:
            finite_array(field.metric, "metric")
        return None
    check_equilibrium_at_goal(field.b, info)
    if kind == "constant":
        certificate = check_lmis(field.a, field.metric, field.gamma, info)
        check_stated_margin(certificate, info)
        return certificate
    return check_pointwise(gamma=field.gamma, metric_mixture=field.metric_mixture, metrics=field.metrics,
                           region=field.certified_region, goal=field.goal, length_scale=field.length_scale,
                           verify=field.verify, a=field.a, info=info)  # fmt: skip
