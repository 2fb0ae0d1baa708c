"""The certificate of a primitive on a product space (a pose): one certificate per factor."""

from __future__ import annotations

import dataclasses

from cdsp.certificates.constant_metric import ConstantMetricCertificate
from cdsp.certificates.pointwise import PointwiseCertificate


@dataclasses.dataclass(frozen=True)
class ProductCertificate:
    """Each factor of the state space certified by its own certificate (each part contracts alone).

    Attributes:
        parts: ``(name, certificate)`` per factor, e.g. ``(("position", ...), ("orientation", ...))``.
    """

    parts: tuple[tuple[str, ConstantMetricCertificate | PointwiseCertificate], ...]

    kind = "product"

    @property
    def margin(self) -> float:
        """The worst (largest) of the parts' margins; negative: every part contracts."""
        return float(max(certificate.margin for _, certificate in self.parts))

    @property
    def conditions(self) -> tuple[str, ...]:
        """Each part's conditions, prefixed with its name."""
        return tuple(f"{name}: {condition}" for name, certificate in self.parts for condition in certificate.conditions)
