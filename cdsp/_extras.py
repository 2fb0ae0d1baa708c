"""Optional dependencies: which extra installs each, and one clear error when it is missing.

``pip install cdsp`` gives the learning core (fit, rollout, model files, recordings as CSV and
NumPy). The extras of pyproject.toml add the rest: ``robots`` (Baxter playback), ``bench``
(the benchmarks and their DMP peer, DTW, figures), ``recordings`` (ROS bags); ``all`` is all
of them. Code that needs an extra asks for it here, so a missing one is a
:class:`~cdsp.exceptions.MissingExtraError` that says what to install, not a bare
``ModuleNotFoundError``.
"""

from __future__ import annotations

import importlib
import importlib.util
from types import ModuleType

from cdsp.exceptions import MissingExtraError

#: The modules (import names) each extra provides, as pyproject.toml declares them.
#: example-robot-data has no module: :func:`robots.baxter.baxter_urdf_path` looks for its files.
EXTRAS: dict[str, tuple[str, ...]] = {
    "robots": ("pinocchio", "qpsolvers", "daqp", "toppra", "meshcat", "fast_simplification"),
    "bench": ("movement_primitives", "pytransform3d", "dtw", "matplotlib", "tqdm", "pebble"),
    "recordings": ("rosbags",),
    "ray": ("ray",),
}


def require(module: str, extra: str, what: str) -> ModuleType:
    """Import ``module``, which the extra ``extra`` installs.

    Args:
        module: Import name, e.g. ``"dtw"`` or ``"rosbags.highlevel"``.
        extra: The extra that provides it, e.g. ``"bench"``.
        what: What needs it, for the message, e.g. ``"DTW distances"``.

    Raises:
        MissingExtraError: The module (or one it imports) cannot be imported.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise _missing(extra, what, (exc.name or module,)) from exc


def require_extra(extra: str, what: str) -> None:
    """Check that every module of the extra is installed, without importing any of them.

    Entry points (``cdsp demo``, ``cdsp play``, ``cdsp bench``) call it before any work, so a
    long run cannot fail half-way on a missing package.

    Raises:
        MissingExtraError: Some are missing (the message names them and the extra).
    """
    missing = tuple(name for name in EXTRAS[extra] if not _installed(name))
    if missing:
        raise _missing(extra, what, missing)


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a broken parent package, or a module without a spec
        return False


def _missing(extra: str, what: str, modules: tuple[str, ...]) -> MissingExtraError:
    return MissingExtraError(
        f"{what} needs cdsp's {extra!r} extra: pip install 'cdsp[{extra}]' (in a source tree: "
        f"pip install '.[{extra}]'); not installed: {', '.join(modules)}",
        extra=extra,
        modules=modules,
    )
