"""Errors raised by cdsp.

Every error cdsp raises derives from :class:`CdspError`, so ``except CdspError`` catches
them all. Errors that describe a result (a solver status, a file) keep it as attributes,
so a caller can react to the data rather than parse the message.
"""

from __future__ import annotations

import os
from typing import Any


def _rebuild(cls: type[CdspError], args: tuple[Any, ...], state: dict[str, Any]) -> CdspError:
    """Recreate an error from its pickled parts without calling ``__init__``."""
    error = cls.__new__(cls)
    error.args = args
    error.__dict__.update(state)
    return error


class CdspError(Exception):
    """Base class of every error raised by cdsp."""

    def __reduce__(self) -> tuple[Any, ...]:
        # Subclasses take keyword-only data, which Exception's default pickling drops;
        # errors must survive the trip back from a worker process.
        return _rebuild, (type(self), self.args, dict(self.__dict__))


class DemonstrationError(CdspError, ValueError):
    """A demonstration (or a set of them) is not usable input.

    Raised for wrong shapes, NaN or inf values, time that does not increase, motions of
    zero length, demonstrations that end at different goals, and unknown dataset names.

    Attributes:
        index: Position of the offending demonstration in the list that was checked,
            or ``None`` when the error is not about one demonstration of a list.
    """

    def __init__(self, message: str, *, index: int | None = None) -> None:
        super().__init__(message)
        self.index = index


class MetricInputError(CdspError, ValueError):
    """Arrays passed to a metric in :mod:`cdsp.metrics` have unusable shapes or values.

    Attributes:
        argument: Name of the offending argument (for example ``"repro_x"``).
    """

    def __init__(self, message: str, *, argument: str) -> None:
        super().__init__(message)
        self.argument = argument


class ParameterError(CdspError, ValueError):
    """An argument of a cdsp function has an unusable value: wrong shape, NaN, out of range.

    Raised, for example, for an unknown method, a non-positive rate or step, or a state of
    the wrong dimension given to a primitive.
    """


class SolverError(CdspError):
    """IPOPT failed to produce a usable solution.

    Attributes:
        status: IPOPT's return status (for example ``"Invalid_Number_Detected"``).
        iterations: Number of IPOPT iterations performed before it stopped.
    """

    def __init__(self, message: str, *, status: str, iterations: int) -> None:
        super().__init__(message)
        self.status = status
        self.iterations = iterations


class FitError(CdspError):
    """A fit ran but its result is unusable, so no model is handed back.

    Raised when the learned field reproduces the training velocities worse than the trivial
    linear field ``-c (x - x*)`` fitted to the same data.

    Attributes:
        velocity_error: Mean squared velocity error of the learned field (scaled units).
        baseline_error: The same error of the linear baseline field.
    """

    def __init__(self, message: str, *, velocity_error: float, baseline_error: float) -> None:
        super().__init__(message)
        self.velocity_error = velocity_error
        self.baseline_error = baseline_error


class CertificateError(CdspError):
    """A fitted model fails its numerical contraction check and is not handed back.

    Attributes:
        status: The solver's return status for the fit that produced the model.
        worst_eigenvalue: Largest eigenvalue of ``A_k^T M + M A_k + gamma M`` over the
            components; positive means the contraction inequality is violated.
        condition: The condition of :mod:`cdsp.certificates.checker` that failed (for example
            ``"metric positive definite"``), or ``None``.
    """

    def __init__(self, message: str, *, status: str, worst_eigenvalue: float, condition: str | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.worst_eigenvalue = worst_eigenvalue
        self.condition = condition


class RolloutError(CdspError):
    """A certified primitive's rollout diverged (non-finite or far beyond its start distance).

    A certified field cannot diverge under a stable step; this means the state left the
    region its certificate covers (``cdsp-sd``) or the numbers are broken. No trajectory is
    handed back.

    Attributes:
        step: The output step at which the divergence was detected.
    """

    def __init__(self, message: str, *, step: int) -> None:
        super().__init__(message)
        self.step = step


class ModelFileError(CdspError):
    """A saved model file is corrupt, written by a newer cdsp, or unreadable.

    Attributes:
        path: The file that could not be loaded.
    """

    def __init__(self, message: str, *, path: str | os.PathLike[str]) -> None:
        super().__init__(message)
        self.path = path


class QuaternionError(CdspError, ValueError):
    """Quaternions are unusable: wrong shape, NaN or inf, zero, or not unit.

    cdsp stores quaternions scalar first, ``(w, x, y, z)``; a norm far from 1 often means
    the columns are in another order.
    """


class UsageError(CdspError):
    """A command-line option value that is well-formed but does not fit.

    Raised by ``cdsp`` subcommands and benchmark suites (for example an output path that
    cannot be written, or two options that exclude each other); the command line reports it
    on one line and exits 2.
    """


class MissingExtraError(CdspError, ImportError):
    """An optional part of cdsp is used, but the extra that installs its packages is not.

    The learning core needs no extra; the Baxter playback needs ``robots``, the benchmarks
    ``bench`` and ROS bags ``recordings`` (pyproject.toml). An :class:`ImportError` too, so
    code that tests for an optional package with ``except ImportError`` keeps working.

    Attributes:
        extra: The extra to install, e.g. ``"robots"`` (``pip install 'cdsp[robots]'``).
        modules: The missing modules, by import name.
    """

    def __init__(self, message: str, *, extra: str, modules: tuple[str, ...]) -> None:
        super().__init__(message)
        self.extra = extra
        self.modules = modules


class ExportError(CdspError):
    """A primitive cannot be exported as C code, or an export cannot be used.

    Raised by :mod:`cdsp.export` for an uncertified model (unless asked for explicitly), an
    output folder that holds something else than an export, and an export whose files do not
    match (a library built from another model, a changed model file).

    Attributes:
        path: The file or folder at fault, or ``None``.
    """

    def __init__(self, message: str, *, path: str | os.PathLike[str] | None = None) -> None:
        super().__init__(message)
        self.path = path


class CompilerError(ExportError):
    """The generated C code cannot be compiled: no C compiler was found, or it failed.

    Attributes:
        path: The folder the code was being built in, or ``None``.
        compiler: The compiler tried (``None`` when none was found).
        output: What the compiler printed (empty when none was found).
    """

    def __init__(self, message: str, *, path: str | os.PathLike[str] | None = None, compiler: str | None = None,
                 output: str = "") -> None:  # fmt: skip
        super().__init__(message, path=path)
        self.compiler = compiler
        self.output = output


class LibraryError(CdspError):
    """A skill library folder cannot be used: not a library, an unreadable or edited index, a model that fails its check.

    Raised by :mod:`cdsp.skills` (``cdsp library``, ``cdsp tune``); the message names the
    folder or file and what was expected.
    """


class WorkerLostError(CdspError):
    """A task's worker process died twice while running it (killed, out of memory, a crash in C code).

    Returned as the task's result by :func:`cdsp.bench.runner.run_tasks` (the other tasks are
    kept); the task was run twice, each time in a fresh worker.
    """


class RegionWarning(UserWarning):
    """A state-dependent primitive's state left the region where its certificate was verified.

    Outside its certified region a ``cdsp-sd`` model still has a field, but no guarantee:
    convergence there is not certified.
    """


class RecordingError(DemonstrationError):
    """A recording file (CSV, NumPy, ROS bag) cannot be turned into demonstrations.

    Raised by :mod:`cdsp.recordings` for missing or unreadable files, undeclared or
    inconsistent column layouts, wrong column counts, NaN rows, time that runs backwards,
    non-unit quaternions, bags without the requested topic, recordings too short to use,
    and goal spreads above the accepted threshold. A subclass of
    :class:`DemonstrationError` because a bad file is bad demonstration input.

    Attributes:
        path: The file (or bag folder) at fault, or ``None`` when the error concerns
            several recordings together (then ``index`` may name the worst one).
        index: Position of the offending demonstration in a list, or ``None``.
    """

    def __init__(
        self, message: str, *, path: str | os.PathLike[str] | None, index: int | None = None
    ) -> None:
        super().__init__(message, index=index)
        self.path = path
