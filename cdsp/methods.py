"""The learning methods cdsp knows: one registry for the library, the command line and the benchmarks.

Each entry says what a method's models carry (a certificate, and of which kind) and whether a
time law can time them; :data:`cdsp.learn.fitting.FITTERS` maps each name to the function that fits it.
A new method is one entry here plus one fitting function there (docs/architecture.md).
"""

from __future__ import annotations

import dataclasses

from cdsp.exceptions import ParameterError


@dataclasses.dataclass(frozen=True)
class Method:
    """What a learning method produces.

    Attributes:
        name: the name used by :func:`cdsp.fit`, ``cdsp fit --method`` and the benchmarks.
        summary: one line for ``--help`` and the docs.
        metric: ``"constant"`` (LMIs in one metric M), ``"state-dependent"`` (a pointwise
            condition on a region), ``"warped"`` (LMIs in one metric M in learned coordinates,
            through a diffeomorphism) or None (no certificate).
        kind: the kind of primitive its models are saved as (:mod:`cdsp.io`).
    """

    name: str
    summary: str
    metric: str | None
    kind: str

    @property
    def certified(self) -> bool:
        """Whether its models carry a contraction certificate."""
        return self.metric is not None

    @property
    def timed(self) -> bool:
        """Whether a time law can time its models (it needs one constant metric)."""
        return self.metric == "constant"


METHODS: dict[str, Method] = {
    method.name: method
    for method in (
        Method("cdsp", "learned constant contraction metric (the default)", "constant", "position"),
        Method("cdsp-traj", "learned constant metric, refitted to the demonstrations' reproductions (trajectory problem)",
               "constant", "position"),
        Method("cdsp-sd", "learned state-dependent metric, certified on a region", "state-dependent", "position-sd"),
        Method("cdsp-warp", "constant metric in learned coordinates (a diffeomorphism), certified everywhere",
               "warped", "position-warp"),
        Method("seds", "SEDS baseline: identity metric", "constant", "position"),
        Method("gmr", "unconstrained regression, no guarantee", None, "position"),
    )
}

#: The names, in the order the command line lists them.
NAMES: tuple[str, ...] = tuple(METHODS)
#: Methods whose models carry one constant metric (LMIs) and can be timed.
CONSTANT_METRIC: tuple[str, ...] = tuple(name for name, m in METHODS.items() if m.metric == "constant")
#: Methods whose models carry a certificate.
CERTIFIED: tuple[str, ...] = tuple(name for name, m in METHODS.items() if m.certified)


def method(name: object) -> Method:
    """The registered method called ``name``.

    Raises:
        ParameterError: no method has that name (the message lists them).
    """
    if not isinstance(name, str) or name not in METHODS:
        raise ParameterError(f"method must be one of {', '.join(NAMES)}, got {name!r}")
    return METHODS[name]
