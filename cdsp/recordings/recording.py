"""A recording as read from a file: raw samples, before any preprocessing."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from cdsp.data.demonstration import BEYOND_MAGNITUDE, first_beyond_magnitude
from cdsp.exceptions import RecordingError


@dataclasses.dataclass(frozen=True, eq=False)
class Recording:
    """Samples of one recorded motion exactly as the file holds them (converted to float64).

    The arrays are validated for shape, NaN and magnitude only (a position or quaternion
    component beyond :data:`cdsp.data.demonstration.MAX_MAGNITUDE` is a corrupted value, not a
    unit): time may still be uneven, duplicated, missing (NaN) or decreasing, and quaternions may
    be off unit norm. Turning a recording into a demonstration is :func:`cdsp.recordings.preprocess.preprocess`'s job.

    Attributes:
        path: the file (or ROS 2 bag folder) it came from.
        label: name for messages and reports, e.g. ``"pouring.npy[3]"``.
        t: sample times, shape (n,) [s]; NaN marks a missing timestamp.
        position: shape (n, d), d = 2 or 3 [file units].
        quaternion: shape (n, 4), scalar first ``(w, x, y, z)``, or ``None``.
        source: how the samples were read (layout, topic, clock), for the report.
    """

    path: Path
    label: str
    t: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray | None
    source: str

    def __post_init__(self) -> None:
        position = np.array(self.position, dtype=np.float64)
        n = position.shape[0] if position.ndim == 2 else -1
        if position.ndim != 2 or position.shape[1] not in (2, 3):
            raise self.error(f"expected positions of shape (n, 2) or (n, 3), got {position.shape}")
        if n < 2:
            raise self.error(f"a single-sample recording ({n} sample): a demonstration needs at least 2")
        t = np.array(self.t, dtype=np.float64)
        if t.shape != (n,):
            raise self.error(f"expected {n} timestamps to match the positions, got shape {t.shape}")
        infinite = np.flatnonzero(np.isinf(t))  # NaN is a missing stamp (dropped later); inf is an error
        if infinite.size:
            raise self.error(f"timestamp at sample {int(infinite[0])} is infinite")
        _check_finite(self, "position", position)
        quaternion = None
        if self.quaternion is not None:
            quaternion = np.array(self.quaternion, dtype=np.float64)
            if quaternion.shape != (n, 4):
                raise self.error(f"expected quaternions of shape ({n}, 4), got {quaternion.shape}")
            _check_finite(self, "quaternion", quaternion)
        for name, array in (("t", t), ("position", position), ("quaternion", quaternion)):
            if array is not None:
                array.setflags(write=False)
            object.__setattr__(self, name, array)
        object.__setattr__(self, "path", Path(self.path))

    @property
    def n_samples(self) -> int:
        """Number of samples n, as read."""
        return int(self.position.shape[0])

    @property
    def has_orientation(self) -> bool:
        """Whether the recording holds quaternions."""
        return self.quaternion is not None

    def error(self, problem: str) -> RecordingError:
        """A :class:`RecordingError` about this recording, naming it first."""
        return RecordingError(f"{self.label}: {problem}", path=self.path)


def _check_finite(recording: Recording, name: str, array: np.ndarray) -> None:
    bad = np.argwhere(~np.isfinite(array))
    if bad.size:
        row, column = (int(v) for v in bad[0])
        kind = "NaN" if np.isnan(array[row, column]) else "inf"
        raise recording.error(f"{name} holds {kind} at sample {row} (component {column})")
    huge = first_beyond_magnitude(array)
    if huge is not None:
        row, column = huge
        raise recording.error(f"{name} holds {array[row, column]:.6g} at sample {row} (component {column}), {BEYOND_MAGNITUDE}")
