"""The camera: its pose and pinhole projection, and the pre-filter that turns raw joint
positions into the position/velocity measurements of ANIE (seed section 2.3.3).

Frames: the robot frame has its origin at the robot base, x towards the person, z up, the
table top at z = 0 [m]. A point is mapped to the camera frame by ``p_c = R p_r + T``
(seed eq. 2.3.3). The measurement of the 24-dimensional arm state is then
``y = H x + b`` with ``H = blockdiag(R, ..., R)`` (eight blocks: four positions, four
velocities) and ``b = [T; T; T; T; 0]``; ANIE uses the shifted ``z = y - b = H x + v``.

The pre-filter stands in for the seed's appendix-A Kalman filter (not in the seed text): a
constant-acceleration Kalman filter per coordinate, run causally (online), giving position,
velocity and acceleration estimates. Every coordinate has the same model, so one (3, 3)
covariance and gain serve all of them.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cdsp._arrays import readonly_copy
from cdsp._keywords import check_keywords
from cdsp.exceptions import ParameterError

#: Default white-jerk spectral density of the pre-filter [m^2/s^5].
DEFAULT_JERK_DENSITY = 30.0


def rotation_from_axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix for a rotation by ``angle`` [rad] about unit ``axis`` (Rodrigues)."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


@dataclasses.dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera with pose ``p_c = rotation @ p_r + translation``.

    Camera axes: z along the optical axis, x to the image's right, y down the image.

    Attributes:
        rotation: R_rc, shape (3, 3), robot frame to camera frame.
        translation: T_rc, shape (3,) [m].
        focal: focal length [pixels].
        width, height: image size [pixels]; the principal point is the image centre.
    """

    rotation: np.ndarray
    translation: np.ndarray
    focal: float = 525.0
    width: int = 640
    height: int = 480

    def __post_init__(self) -> None:
        r = np.asarray(self.rotation, dtype=np.float64)
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-9) or np.linalg.det(r) < 0:
            raise ParameterError(f"camera rotation must be a (3, 3) rotation matrix, got shape {r.shape}")
        t = np.asarray(self.translation, dtype=np.float64)
        if t.shape != (3,):
            raise ParameterError(f"camera translation must have shape (3,), got {t.shape}")
        object.__setattr__(self, "rotation", readonly_copy(r))
        object.__setattr__(self, "translation", readonly_copy(t))

    @classmethod
    def looking_at(cls, position, target, **kwargs) -> Camera:
        """A camera at ``position`` [m] (robot frame) whose optical axis points at ``target``.

        ``kwargs`` are the other fields of the camera (its intrinsics).
        """
        intrinsics = [f.name for f in dataclasses.fields(cls) if f.init and f.name not in ("rotation", "translation")]
        check_keywords("Camera.looking_at", kwargs, intrinsics)
        position = np.asarray(position, dtype=np.float64)
        forward = np.asarray(target, dtype=np.float64) - position
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        rotation = np.vstack([right, down, forward])  # rows: camera axes in robot coordinates
        return cls(rotation=rotation, translation=-rotation @ position, **kwargs)

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """Robot-frame points (..., 3) to camera-frame points (..., 3)."""
        return points @ self.rotation.T + self.translation

    def to_robot(self, points: np.ndarray) -> np.ndarray:
        """Camera-frame points (..., 3) to robot-frame points (..., 3)."""
        return (points - self.translation) @ self.rotation

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (..., 2) of robot-frame points (..., 3) in front of the camera."""
        pc = self.to_camera(points)
        return self.focal * pc[..., :2] / pc[..., 2:3] + np.array([self.width / 2, self.height / 2])

    def state_measurement_matrix(self, n_points: int = 4) -> np.ndarray:
        """H = blockdiag(R, ..., R) for a state of ``n_points`` positions then their velocities."""
        return np.kron(np.eye(2 * n_points), self.rotation)

    def measurement_offset(self, n_points: int = 4) -> np.ndarray:
        """b = [T; ...; T; 0; ...; 0]: positions carry the translation, velocities do not."""
        return np.concatenate([np.tile(self.translation, n_points), np.zeros(3 * n_points)])


def _constant_acceleration_model(dt: float, jerk_density: float) -> tuple[np.ndarray, np.ndarray]:
    f = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    q = jerk_density * np.array([
        [dt**5 / 20, dt**4 / 8, dt**3 / 6], [dt**4 / 8, dt**3 / 3, dt**2 / 2], [dt**3 / 6, dt**2 / 2, dt],
    ])
    return f, q


def prefilter_steady_covariance(dt: float, noise_std: float, jerk_density: float = DEFAULT_JERK_DENSITY) -> np.ndarray:
    """Steady-state posterior covariance (3, 3) of the pre-filter for one coordinate.

    Its (position, velocity) block is the noise of the measurements ANIE receives; it is how
    :func:`cdsp.intent.calibration.measurement_noise` sets Sigma_z without ground truth.
    """
    f, q = _constant_acceleration_model(dt, jerk_density)
    r = noise_std**2
    p = np.diag([r, 1.0, 10.0])
    for _ in range(2000):
        pred = f @ p @ f.T + q
        gain = pred[:, 0] / (pred[0, 0] + r)
        new = pred - np.outer(gain, pred[0])
        if np.allclose(new, p, rtol=1e-12, atol=1e-15):
            break
        p = new
    return p


def prefilter_positions(
    positions: np.ndarray,
    dt: float,
    *,
    noise_std: float,
    jerk_density: float = DEFAULT_JERK_DENSITY,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Causal constant-acceleration Kalman filter on each coordinate of a position sequence.

    Args:
        positions: raw measurements, shape (T, ...) [m]; every trailing entry is one coordinate.
        dt: sampling period [s].
        noise_std: measurement noise standard deviation [m].
        jerk_density: white-jerk spectral density of the model [m^2/s^5].

    Returns:
        ``(position, velocity, acceleration)`` estimates, each of the shape of ``positions``.
    """
    raw = np.asarray(positions, dtype=np.float64)
    if raw.ndim < 1 or len(raw) < 1 or not np.all(np.isfinite(raw)):
        raise ParameterError(f"expected finite positions of shape (T, ...), got {raw.shape}")
    flat = raw.reshape(len(raw), -1)
    f, q = _constant_acceleration_model(dt, jerk_density)
    r = noise_std**2
    state = np.zeros((3, flat.shape[1]))
    state[0] = flat[0]
    p = np.diag([r, 0.05, 1.0])  # at rest at the first sample, uncertain acceleration
    out = np.empty((len(flat), 3, flat.shape[1]))
    out[0] = state
    for i in range(1, len(flat)):
        state = f @ state
        p = f @ p @ f.T + q
        gain = p[:, 0] / (p[0, 0] + r)
        state = state + np.outer(gain, flat[i] - state[0])
        p = p - np.outer(gain, p[0])
        out[i] = state
    shape = raw.shape
    return out[:, 0].reshape(shape), out[:, 1].reshape(shape), out[:, 2].reshape(shape)
