"""Pieces shared by the ``cdsp`` subcommands: exit codes, output checks and helpers.

The value types of options are in :mod:`cdsp._argument_types` (the benchmark suites use them too).
"""

from __future__ import annotations

import math
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cdsp.exceptions import UsageError

if TYPE_CHECKING:
    import numpy as np

# numpy is imported inside the helpers that need it: building the parser must not load it.

EXIT_OK = 0
EXIT_FAILED = 1  # ``cdsp play`` / ``cdsp demo``: the input was fine, a run did not converge within the limits
EXIT_ERROR = 2
EXIT_BUG = 70  # an unexpected exception: a bug in cdsp, shown with its traceback (sysexits' EX_SOFTWARE)
EXIT_INTERRUPTED = 130

#: The exit codes of ``cdsp play`` and every ``cdsp demo``, as their --help states them.
PLAYBACK_EXIT_CODES = (
    "Exit codes: 0 every run (playback, push, goal change) converged within the joint limits "
    "(and, for a cdsp-sd model, inside its certified region); 1 a run did not (the summary says "
    "FAILED and why); 2 bad input (an unreadable or unplayable model or data file, a bad option, "
    "an output path that cannot be written, a start pose the arm cannot reach)."
)

# Options whose value may start with "-" (a negative coordinate), e.g. "--start -3,4".
_VECTOR_OPTIONS = ("--start",)


def check_destination(path: Path, option: str, *, folder: bool = False, example: str = "model.json") -> None:
    """Refuse an output path that cannot be written, before any work is done.

    A file destination (``folder=False``) must not be a folder, and its folder must exist and
    accept new files (the file is written beside it, then moved over it). A folder destination
    may be missing (it is created, with its parents), but must not be a file, and the nearest
    existing folder above it must accept new entries. Messages name the user's path and the
    option, never a temporary file.

    Args:
        path: The destination as the user gave it.
        option: The option that gave it, e.g. ``"-o"`` or ``"--out"``.
        folder: Whether the destination is a folder (else a file).
        example: A file name the message suggests when a file destination is a folder.

    Raises:
        UsageError: The destination cannot be written; the message says why.
    """
    where = f"{option} {path}"
    if folder:
        if path.exists() and not path.is_dir():
            raise UsageError(f"{where}: expected a folder, but this is a file; give a folder name")
        existing = path
        while not existing.exists() and existing != existing.parent:
            existing = existing.parent
        if not existing.is_dir():
            raise UsageError(f"{where}: cannot create the folder, {existing} is a file")
        _check_writable(existing, where)
        return
    if path.is_dir():
        raise UsageError(f"{where}: this is a folder; give a file name, e.g. {path / example}")
    if path.exists() and not path.is_file():  # a device or a pipe would be replaced by a file
        raise UsageError(f"{where}: not a regular file; give a file name")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise UsageError(f"{where}: the folder {parent} does not exist; create it first (mkdir -p {parent})")
    if not parent.is_dir():
        raise UsageError(f"{where}: {parent} is not a folder")
    _check_writable(parent, where)


def _check_writable(directory: Path, where: str) -> None:
    # Try what the atomic writers do (a new file in the folder): permission bits alone do not
    # say it (root ignores them, a read-only file system has none).
    try:
        with tempfile.TemporaryFile(dir=directory):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise UsageError(f"{where}: cannot write in the folder {directory} ({reason.lower()})") from None


def _components_text(value: Any) -> str:
    if isinstance(value, (tuple, list)):
        return "best of " + ",".join(str(k) for k in value)
    return str(value)


def _join_vector_values(argv: list[str]) -> list[str]:
    """Turn ``--start -3,4`` into ``--start=-3,4`` (argparse would read -3,4 as an option)."""
    joined: list[str] = []
    i = 0
    while i < len(argv):
        token = argv[i]
        if token in _VECTOR_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-"):
            joined.append(f"{token}={argv[i + 1]}")
            i += 2
            continue
        joined.append(token)
        i += 1
    return joined


def _training_dt(primitive: Any, info: dict[str, Any]) -> float | None:
    """Mean sampling step of the training data, if the model records enough to know it."""
    dt = _first(info, "mean_dt", "dt")
    if dt is not None:
        return float(dt)
    n_samples, n_demos = info.get("n_samples"), info.get("n_demonstrations")
    duration = getattr(primitive, "time_scale", None)  # the demonstrations' mean duration [s]
    if not (n_samples and n_demos and duration) or n_samples / n_demos <= 1:
        return None
    return float(duration) / (n_samples / n_demos - 1)


def _certificate(eig: float | None, method: str) -> str:
    if eig is None:
        return f"n/a ({method} carries no contraction certificate)"
    verdict = "< 0: contraction certificate holds" if eig < 0 else ">= 0: NOT certified"
    return f"{eig:.3e} ({verdict})"


def _certified_margin(primitive: Any) -> float | None:
    try:
        value = primitive.certified_margin
    except (AttributeError, NotImplementedError):
        return None
    import numpy as np

    if value is None or not np.isfinite(value):
        return None
    return float(value)


def _first(info: dict[str, Any], *keys: str) -> Any:
    for key in keys:
        if info.get(key) is not None:
            return info[key]
    return None


def _fmt(value: Any, spec: str) -> str:
    return "-" if value is None else f"{value:{spec}}"


def _vec(x: np.ndarray) -> str:
    import numpy as np

    return "(" + ", ".join(f"{value:.4g}" for value in np.asarray(x, dtype=float)) + ")"


def _goal_spread_rows(info: dict[str, Any]) -> list[tuple[str, str]]:
    """``cdsp fit`` / ``cdsp info``: how far the demonstrations' goals spread before any alignment."""
    position = _first(info, "position_goal_spread", "goal_spread")
    relative = _first(info, "position_goal_spread_relative", "goal_spread_relative")
    angle = _first(info, "orientation_goal_spread_rad", "goal_spread_rad")
    parts = [] if position is None else [f"position {position:.3g}" + ("" if relative is None else f" ({100 * relative:.3g} % of the motion's size)")]
    parts += [] if angle is None else [f"orientation {angle:.3g} rad"]
    if not parts:
        return []
    return [("goal spread", ", ".join(parts) + ("; aligned onto the mean goal" if info.get("aligned_goals") else ""))]


def _stage_text(stage: dict[str, Any]) -> str:
    """One solve of a fit (an entry of the model's ``info["stages"]``), named by its problem."""
    name = str(stage.get("problem", "?"))
    if stage.get("n_components") is not None:
        name += f" K={stage['n_components']}"
    text = f"{name}: {stage.get('status', '?')}"
    if stage.get("iterations") is not None:
        text += f" in {stage['iterations']} {'solves' if stage.get('problem') == 'convex sequential' else 'it'}"
    if stage.get("polish_status") is not None:  # the joint problem is capped; the regression problem then restores the LMIs
        text += f", then regression K={stage.get('n_components', '?')}: {stage['polish_status']}"
        if stage.get("polish_iterations") is not None:
            text += f" in {stage['polish_iterations']} it"
    if stage.get("error"):
        text += " (no candidate)"
    return text


def _solver_rows(prefix: str, info: dict[str, Any], status_keys: Sequence[str] = ("solver_status", "status")) -> list[tuple[str, str]]:
    """``cdsp fit`` / ``cdsp info``: the selected candidate's final solver status, named by its stage,
    and every stage of the fit with its own status (``info["stages"]``)."""
    status = _first(info, *status_keys)
    iterations = _first(info, "iterations", "iter_count", "n_iterations")
    stages = [stage for stage in info.get("stages") or () if isinstance(stage, dict)]
    text = status or "-"
    if status is not None and info.get("selected") is not None:
        text += f" (final solve of the selected candidate, {info['selected']})"
    if iterations is not None:
        text += f"; {iterations} iterations" + (f" over {len(stages)} stage(s)" if stages else "")
    rows = [(f"{prefix}solver", text)]
    if stages:
        rows.append((f"{prefix}stages", "; ".join(_stage_text(stage) for stage in stages)))
    return rows


def _timing_row(label: str, part: Any) -> tuple[str, str]:
    """``cdsp fit`` / ``cdsp info``: a part's time law, or its field's own speed."""
    law = getattr(part, "time_law", None)
    return (label, "the field's own speed" if law is None else law.describe())


def _region_rows(prefix: str, part: Any) -> list[tuple[str, str]]:
    """``cdsp fit`` / ``cdsp info``: a cdsp-sd part's pointwise certificate and its region."""
    region = part.certified_region
    return [
        (f"{prefix}certified margin", f"{part.certified_margin:.3e} (largest eigenvalue of "
                                      + ("the LMIs of the one constant metric" if region.is_global
                                         else "the pointwise condition on the dense check grid") + "; < 0: certified)"),
        (f"{prefix}certified region", region.describe() if region.is_global
         else f"box {_vec(region.box.lower)} .. {_vec(region.box.upper)}, V(x) <= {region.level:.4g}"),
    ] + _starts_rows(prefix, part.info)


def _starts_rows(prefix: str, info: Any) -> list[tuple[str, str]]:
    """``cdsp fit`` / ``cdsp info``: how many demonstration starts the cdsp-sd fit found in its region."""
    inside, total = (info or {}).get("starts_in_region"), (info or {}).get("n_starts")
    if inside is None or total is None:
        return []
    return [(f"{prefix}demonstration starts", f"{inside} of {total} inside the certified region"
             + ("" if (info or {}).get("state_dependent") else "; constant-metric candidate selected"))]


def _warp_rows(prefix: str, part: Any) -> list[tuple[str, str]]:
    """``cdsp fit`` / ``cdsp info``: a cdsp-warp model's warp and what its certificate checked."""
    certificate = part.certificate
    info = part.info
    chosen = info.get("selected")
    return [
        (f"{prefix}warp", f"{certificate.warp_steps} Gaussian-weighted translations (diffeomorphism of R^{part.dim}), "
                          f"least invertibility margin {certificate.warp_margin:.3g} (> 0: invertible everywhere)"
                          + ("" if chosen is None else f"; selected the {chosen} field by training SEA among "
                                                        "those reaching the goal in time")),
        (f"{prefix}certificate", "contraction of the latent field in M (the LMIs) and every warp step's margin, "
                                 "re-checked on load: every start reaches the goal"),
    ] + _probe_rows(prefix, info.get("probe"))  # fmt: skip


def _probe_rows(prefix: str, probe: Any) -> list[tuple[str, str]]:
    """The fit's probe (cdsp.learn.warp.fit.probe_distance): how near the goal runs from starts around it ended."""
    if not isinstance(probe, dict) or "distance_scaled" not in probe:
        return []  # a model saved before the probe existed
    kept_refit = probe.get("kept") == "refit"
    distance = probe.get("refit_distance_scaled") if kept_refit else probe["distance_scaled"]
    text = (f"runs from starts all around the goal at half the demonstrations' reach end {_distance(distance)} "
            f"in half their time")  # fmt: skip
    if "refit_error" in probe:
        text += f"; the refit at gamma {probe['refit_gamma']:g} failed ({probe['refit_error']}), the first fit kept"
    elif "refit_gamma" in probe:
        text += (f"; refitted at gamma {probe['refit_gamma']:g} (the gamma {probe['gamma']:g} fit ended "
                 f"{_distance(probe['distance_scaled'])}), the {'refit' if kept_refit else 'first fit'} kept")  # fmt: skip
    return [(f"{prefix}probe", text)]


def _distance(value: Any) -> str:
    """A probe distance (scaled units) as text; a file without a finite number says so rather than failing."""
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
        return f"{value:.2g} L from it"
    return "not near the goal (the run diverged)"


def _print_rows(rows: Sequence[tuple[str, Any]]) -> None:
    width = max(len(name) for name, _ in rows)
    for name, value in rows:
        print(f"{name:<{width}}  {value}")


def _progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _version() -> str:
    import cdsp

    return str(getattr(cdsp, "__version__", "unknown"))
