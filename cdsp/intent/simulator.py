"""A synthetic reaching-motion simulator (no camera is available): arm, scene, camera, gaze.

Everything here is SYNTHETIC. It stands in for the seed's Kinect recordings with the
features the seed's experiments depend on, and is deterministic for a given seed:

- A 4-point arm (shoulder, elbow, wrist, palm) of a subject with its own segment lengths,
  shoulder position, tempo, path curvature, velocity-profile skew, elbow swivel, hand pitch
  and torso lean. The palm follows a minimum-jerk profile (Flash & Hogan) in a time warped by
  the subject's skew, plus a curved bulge of subject-specific size and direction, plus a
  small smooth wander; the wrist sits behind the palm along the pitched hand direction; the
  elbow comes from two-link inverse kinematics with the swivel angle; the shoulder leans
  towards the goal (and further when the goal is out of reach).
- Change of mind: in some reaches the hand first heads for another object; part-way a second
  minimum-jerk sub-movement to the true goal is superimposed (Flash & Henis 1991).
- Scenes of 4 objects on a table, either spread out or cluttered (objects a few cm apart).
- A camera on the robot's head at 30 Hz with joint-position noise larger along the optical
  axis (as a depth camera's) and occasional tracking glitches, then the causal pre-filter of
  :mod:`cdsp.intent.camera`. The noise model, against what is published for the seed's sensor
  (Kinect): a structured-light depth camera's random depth error grows with the square of the
  range, from a few millimetres at 1 m to about 4 cm at 5 m (Khoshelham & Elberink, Sensors
  2012), and lateral errors are smaller; a skeleton tracker's joint estimates add their own
  frame-to-frame jitter of the order of a centimetre and occasional outliers (Wang et al.,
  "Evaluation of pose tracking accuracy in the first and second generations of Microsoft
  Kinect", 2015, fit a mixture of a Gaussian and a uniform outlier distribution). Here, at
  the 0.8-1.3 m of the simulated arm from the camera: white noise of 8 mm across and 12 mm
  along the optical axis (:data:`NOISE_LATERAL`, :data:`NOISE_DEPTH`), constant over the
  range (the arm spans too little depth for the quadratic growth to matter), independent
  between joints and frames, plus glitches (:data:`GLITCH_RATE` per joint and frame, of
  :data:`GLITCH_SIZE`) for the outliers. Not modelled: occlusion, the tracker's bias on a
  joint (a systematic offset), and the correlation of errors between neighbouring joints.
- Reach durations as the seed's recordings (its experiment 1: "roughly 100 to 125 frames" at
  30 Hz): 20-30 frames at rest before the onset, the movement (its time grows with the
  distance and the subject's tempo, :data:`DURATION_BASE`), 10 frames held at the goal; the
  nominal subject's reaches without a change of mind last 100-125 frames in the benchmark's
  experiment 1 (5 seeds; up to 126 in other sessions), a change of mind
  makes a reach longer.
- A gaze heat map per reach (at its first frame), informative most of the time (centred on the
  object the person first looks at: the first target) and misleading sometimes (centred on
  another object).

Units: m, s; robot frame as in :mod:`cdsp.intent.camera` (table top at z = 0, the person at
x ~ 1 m facing the robot). Trials start a few frames before motion onset and hold a few
frames at the goal.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from cdsp.exceptions import ParameterError
from cdsp.intent.camera import Camera, prefilter_positions

#: Sampling period of the camera [s] (the seed's Ts = 1/30 s).
FRAME_PERIOD = 1.0 / 30.0
#: Joint names, in state order.
JOINTS = ("shoulder", "elbow", "wrist", "palm")
#: Joint-position noise std across / along the optical axis [m].
NOISE_LATERAL = 0.008
NOISE_DEPTH = 0.012
#: Probability per joint and frame of a tracking glitch, and its size [m].
GLITCH_RATE = 0.005
GLITCH_SIZE = 0.03
#: Gaze heat-map resolution (the 640 x 480 image divided by this factor).
GAZE_DOWNSAMPLE = 8
#: Frames of rest before onset (range) and of hold after arrival.
REST_FRAMES = (20, 30)
HOLD_FRAMES = 10
#: Movement time of a reach, ``tempo * (DURATION_BASE + DURATION_PER_METRE * distance)`` [s]
#: times a factor drawn in ``1 +- DURATION_JITTER``: with the rest and hold frames, a reach of
#: the nominal subject is recorded in 100-125 frames at 30 Hz, as the seed's were.
DURATION_BASE = 2.1
DURATION_PER_METRE = 1.3
DURATION_JITTER = 0.05


@dataclasses.dataclass(frozen=True)
class Subject:
    """A simulated person. Lengths [m], angles [rad], tempo [s per (0.55 + 0.9 m)]."""

    name: str
    shoulder: tuple[float, float, float]
    upper_arm: float
    forearm: float
    hand: float
    tempo: float
    curvature: float
    curve_angle: float
    skew: float
    swivel: float
    pitch: float
    lean: float
    start: tuple[float, float, float]

    @property
    def reach(self) -> float:
        return self.upper_arm + self.forearm + self.hand


def default_camera() -> Camera:
    """The robot's head camera looking at the table and the person."""
    return Camera.looking_at([0.0, 0.05, 0.75], [0.8, -0.1, 0.15])


def make_subject(name: str, seed: int, *, nominal: bool = False) -> Subject:
    """A subject drawn from population ranges (``nominal`` gives the average person)."""
    rng = np.random.default_rng(seed)

    def draw(mean: float, half: float) -> float:
        return mean if nominal else float(mean + rng.uniform(-half, half))

    scale = draw(1.0, 0.1)
    return Subject(
        name=name,
        shoulder=(draw(1.02, 0.05), draw(-0.2, 0.04), draw(0.42, 0.05)),
        upper_arm=0.30 * scale,
        forearm=0.27 * scale,
        hand=0.08 * scale,
        tempo=draw(1.0, 0.25),
        curvature=draw(0.12, 0.08),
        curve_angle=draw(0.6, 0.6),
        skew=draw(1.0, 0.2),
        swivel=draw(0.5, 0.3),
        pitch=draw(0.5, 0.2),
        lean=draw(0.06, 0.04),
        start=(draw(0.9, 0.04), draw(-0.22, 0.06), draw(0.08, 0.03)),
    )


def default_subjects(n_new: int = 4, seed: int = 0) -> list[Subject]:
    """The training subject (nominal, "S1") followed by ``n_new`` new subjects S2, S3, ..."""
    return [make_subject("S1", seed, nominal=True)] + [
        make_subject(f"S{i + 2}", seed + 1000 + i) for i in range(n_new)
    ]


@dataclasses.dataclass(frozen=True, eq=False)
class Trial:
    """One simulated reach and what a robot would observe of it.

    Attributes:
        subject: the subject's name.
        goals: candidate goal locations, shape (k, 3) [m, robot frame].
        goal_index: index of the goal finally reached.
        first_index: index of the goal first headed for (differs on a change of mind).
        t: frame times, shape (T,) [s].
        state: true arm state, shape (T, 24): the 4 joint positions then their velocities.
        z: measurements ``H x + v`` (pre-filtered, camera frame, shifted), shape (T, 24).
        z_acceleration: pre-filtered joint accelerations, camera frame, shape (T, 12).
        onset, arrival: frame indices of motion onset and of arrival at the goal.
        sphere_entry: first frame at which the palm is within half the start-goal distance
            of the goal (seed's SC2).
        switch_frame: frame of the change of mind, or None.
        cluttered: the scene's objects are close together.
        gaze_map: gaze heat map over the (downsampled) image, shape (60, 80), sums to 1.
        boxes: objects' boxes in heat-map pixels, shape (k, 4): (col0, row0, col1, row1).
        gaze_informative: the gaze map is centred on the first target.
    """

    subject: str
    goals: np.ndarray
    goal_index: int
    first_index: int
    t: np.ndarray
    state: np.ndarray
    z: np.ndarray
    z_acceleration: np.ndarray
    onset: int
    arrival: int
    sphere_entry: int
    switch_frame: int | None
    cluttered: bool
    gaze_map: np.ndarray
    boxes: np.ndarray
    gaze_informative: bool

    @property
    def goal(self) -> np.ndarray:
        return self.goals[self.goal_index]

    @property
    def palm(self) -> np.ndarray:
        """True palm positions, shape (T, 3)."""
        return self.state[:, 9:12]

    @property
    def n_frames(self) -> int:
        return int(len(self.t))


def minimum_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile ``10 tau^3 - 15 tau^4 + 6 tau^5`` on [0, 1], clipped outside."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)


def make_scene(rng: np.random.Generator, subject: Subject, *, cluttered: bool, n_goals: int = 4) -> np.ndarray:
    """Object locations on the table within the subject's reach, shape (n_goals, 3) [m]."""
    shoulder = np.array(subject.shoulder)
    limit = 0.92 * (subject.reach + subject.lean)
    # The table region of the nominal subject, moved with the subject's shoulder and shrunk about
    # it for a subject of shorter reach (so that every subject's scenes can be reached).
    nominal = make_subject("nominal", 0, nominal=True)
    scale = min(1.0, (subject.reach + subject.lean) / (nominal.reach + nominal.lean))
    origin = np.array(nominal.shoulder[:2])

    def placed(xy: np.ndarray) -> np.ndarray:
        return shoulder[:2] + scale * (xy - origin)

    for _ in range(10_000):
        if cluttered:
            centre = np.array([rng.uniform(0.55, 0.72), rng.uniform(-0.42, 0.05)])
            xy = placed(centre) + rng.uniform(-0.1, 0.1, size=(n_goals, 2))
            min_gap = 0.06
        else:
            xy = placed(np.column_stack([rng.uniform(0.5, 0.78, n_goals), rng.uniform(-0.5, 0.12, n_goals)]))
            min_gap = 0.15
        goals = np.column_stack([xy, rng.uniform(0.03, 0.1, n_goals)])
        gaps = np.linalg.norm(goals[:, None, :2] - goals[None, :, :2], axis=2) + np.eye(n_goals)
        reachable = np.linalg.norm(goals - shoulder, axis=1) < limit
        far_from_start = np.linalg.norm(goals[:, :2] - np.array(subject.start[:2]), axis=1) > 0.15
        if gaps.min() >= min_gap and reachable.all() and far_from_start.all():
            return goals
    raise ParameterError(f"could not place {n_goals} reachable objects for subject {subject.name}")


def _smooth_noise(rng: np.random.Generator, n: int, amplitude: float) -> np.ndarray:
    """Slow random wander of the hand, shape (n, 3): white noise low-passed twice."""
    noise = rng.normal(size=(n + 40, 3))
    kernel = np.hanning(21)
    kernel /= kernel.sum()
    for _ in range(2):
        noise = np.apply_along_axis(lambda c: np.convolve(c, kernel, mode="same"), 0, noise)
    noise = noise[20 : 20 + n]
    return amplitude * noise / max(noise.std(), 1e-12)


def _duration(subject: Subject, distance: float, rng: np.random.Generator) -> float:
    jitter = rng.uniform(1.0 - DURATION_JITTER, 1.0 + DURATION_JITTER)
    return subject.tempo * (DURATION_BASE + DURATION_PER_METRE * distance) * jitter


def _arm_from_palm(subject: Subject, palm: np.ndarray, progress: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Joint positions (T, 4, 3) for a palm path: lean, pitched hand, two-link IK with swivel."""
    shoulder0 = np.array(subject.shoulder)
    towards = goal - shoulder0
    towards[2] = 0.0
    towards /= np.linalg.norm(towards)
    shoulder = shoulder0 + subject.lean * progress[:, None] * towards
    horizontal = palm - shoulder
    horizontal[:, 2] = 0.0
    horizontal /= np.linalg.norm(horizontal, axis=1, keepdims=True)
    pitch = subject.pitch * (0.6 + 0.4 * progress)[:, None]
    hand_dir = np.cos(pitch) * horizontal - np.sin(pitch) * np.array([0.0, 0.0, 1.0])
    wrist = palm - subject.hand * hand_dir
    l1, l2 = subject.upper_arm, subject.forearm
    offset = wrist - shoulder
    dist = np.linalg.norm(offset, axis=1)
    too_far = dist > l1 + l2 - 0.005
    # Out of reach: the trunk leans further, so the shoulder follows the wrist.
    shoulder = np.where(too_far[:, None], wrist - (l1 + l2 - 0.005) * offset / dist[:, None], shoulder)
    offset = wrist - shoulder
    dist = np.linalg.norm(offset, axis=1)
    axis = offset / dist[:, None]
    along = (l1**2 - l2**2 + dist**2) / (2 * dist)
    radius = np.sqrt(np.maximum(l1**2 - along**2, 0.0))
    down = np.array([0.0, 0.0, -1.0])
    e1 = down - (axis @ down)[:, None] * axis
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(axis, e1)
    swivel = subject.swivel * (1.0 - 0.3 * progress)
    elbow = shoulder + along[:, None] * axis + radius[:, None] * (np.cos(swivel)[:, None] * e1 + np.sin(swivel)[:, None] * e2)
    return np.stack([shoulder, elbow, wrist, palm], axis=1)


def _gaze(
    rng: np.random.Generator, camera: Camera, goals: np.ndarray, looked_at: int, informative: bool
) -> tuple[np.ndarray, np.ndarray, int]:
    """A gaze heat map (60, 80) and the objects' boxes in its pixels; the index gazed at."""
    k = len(goals)
    target = looked_at if informative else int(rng.choice([i for i in range(k) if i != looked_at]))
    rows, cols = camera.height // GAZE_DOWNSAMPLE, camera.width // GAZE_DOWNSAMPLE
    centres = camera.project(goals) / GAZE_DOWNSAMPLE
    depth = camera.to_camera(goals)[:, 2]
    half = camera.focal * 0.035 / depth / GAZE_DOWNSAMPLE  # objects ~7 cm across
    boxes = np.column_stack([centres - half[:, None], centres + half[:, None]])
    yy, xx = np.mgrid[0:rows, 0:cols] + 0.5
    fixation = centres[target] + rng.normal(scale=1.5, size=2)
    spread = rng.uniform(1.5, 3.0)
    heat = np.exp(-0.5 * ((xx - fixation[0]) ** 2 + (yy - fixation[1]) ** 2) / spread**2)
    glance = centres[int(rng.integers(k))] + rng.normal(scale=2.0, size=2)  # a saccade elsewhere
    heat += 0.3 * np.exp(-0.5 * ((xx - glance[0]) ** 2 + (yy - glance[1]) ** 2) / 2.5**2)
    heat /= heat.sum()
    heat = 0.95 * heat + 0.05 / heat.size  # some mass everywhere
    return heat, boxes, target


def simulate_trial(
    subject: Subject,
    goals: np.ndarray,
    goal_index: int,
    rng: np.random.Generator,
    *,
    camera: Camera | None = None,
    first_index: int | None = None,
    cluttered: bool = False,
    informative_gaze: bool = True,
) -> Trial:
    """Simulate one reach of ``subject`` to ``goals[goal_index]``.

    Args:
        subject: who reaches.
        goals: candidate objects, shape (k, 3) [m].
        goal_index: the object finally reached.
        rng: random generator (the trial's randomness: start, timing, noise, gaze).
        camera: the observing camera (default :func:`default_camera`).
        first_index: the object first headed for (a change of mind when != goal_index).
        cluttered: recorded in the trial (the scene was made cluttered).
        informative_gaze: the gaze map is centred on the first target (else on another object).

    Returns:
        The :class:`Trial`.
    """
    camera = default_camera() if camera is None else camera
    goals = np.asarray(goals, dtype=np.float64)
    first_index = goal_index if first_index is None else int(first_index)
    dt = FRAME_PERIOD
    start = np.array(subject.start) + np.array([rng.normal(0, 0.03), rng.normal(0, 0.04), rng.normal(0, 0.01)])
    start[2] = max(start[2], 0.03)
    target1 = goals[first_index]
    final = goals[goal_index]
    d1 = float(np.linalg.norm(target1 - start))
    dur1 = _duration(subject, d1, rng)
    switching = first_index != goal_index
    t_switch = rng.uniform(0.3, 0.55) * dur1 if switching else None
    dur2 = _duration(subject, float(np.linalg.norm(final - target1)), rng) if switching else 0.0
    motion_end = (t_switch + dur2) if switching else dur1
    n_rest = int(rng.integers(REST_FRAMES[0], REST_FRAMES[1] + 1))
    n_motion = int(np.ceil(motion_end / dt))
    n = n_rest + n_motion + HOLD_FRAMES + 1
    t = dt * np.arange(n)
    tm = t - n_rest * dt  # time since onset

    skew = subject.skew * rng.uniform(0.92, 1.08)
    tau1 = np.clip(tm / dur1, 0.0, 1.0) ** skew
    s1 = minimum_jerk(tau1)
    direction = (target1 - start) / d1
    up = np.array([0.0, 0.0, 1.0])
    up_perp = up - (up @ direction) * direction
    up_perp /= np.linalg.norm(up_perp)
    lateral = np.cross(direction, up_perp)
    angle = subject.curve_angle + rng.normal(0, 0.25)
    bulge_dir = np.cos(angle) * up_perp + np.sin(angle) * lateral
    bulge = subject.curvature * rng.uniform(0.7, 1.3) * d1 * np.sin(np.pi * s1)
    palm = start + np.outer(s1, target1 - start) + np.outer(bulge, bulge_dir)
    progress = s1.copy()
    switch_frame = None
    if switching:
        s2 = minimum_jerk(np.clip((tm - t_switch) / dur2, 0.0, 1.0) ** skew)
        palm += np.outer(s2, final - target1)
        switch_frame = int(n_rest + round(t_switch / dt))
        progress = np.maximum(progress * (1 - s2), s2)
    moving = (tm > 0) & (tm < motion_end)
    palm += _smooth_noise(rng, n, 0.003) * moving[:, None] * np.sin(np.pi * np.clip(tm / motion_end, 0, 1))[:, None]
    joints = _arm_from_palm(subject, palm, progress, final)
    velocity = np.gradient(joints, dt, axis=0)
    state = np.concatenate([joints.reshape(n, 12), velocity.reshape(n, 12)], axis=1)

    noise_std = np.array([NOISE_LATERAL, NOISE_LATERAL, NOISE_DEPTH])
    raw = camera.to_camera(joints) + rng.normal(size=joints.shape) * noise_std
    glitch = rng.random(size=(n, 4)) < GLITCH_RATE
    raw += glitch[..., None] * rng.normal(scale=GLITCH_SIZE / np.sqrt(3), size=joints.shape)
    pos, vel, acc = prefilter_positions(raw, dt, noise_std=float(np.sqrt(np.mean(noise_std**2))))
    z = np.concatenate([pos.reshape(n, 12), vel.reshape(n, 12)], axis=1) - camera.measurement_offset()

    distance_to_goal = np.linalg.norm(palm - final, axis=1)
    onset = n_rest
    arrival = min(n - 1, n_rest + n_motion)
    radius = 0.5 * float(np.linalg.norm(final - start))
    inside = np.flatnonzero((distance_to_goal <= radius) & (np.arange(n) >= onset))
    sphere_entry = int(inside[0]) if inside.size else arrival
    gaze_map, boxes, _ = _gaze(rng, camera, goals, first_index, informative_gaze)
    return Trial(
        subject=subject.name, goals=goals, goal_index=int(goal_index), first_index=first_index,
        t=t, state=state, z=z, z_acceleration=acc.reshape(n, 12), onset=onset, arrival=arrival,
        sphere_entry=sphere_entry, switch_frame=switch_frame, cluttered=bool(cluttered),
        gaze_map=gaze_map, boxes=boxes, gaze_informative=bool(informative_gaze),
    )


def simulate_session(
    subject: Subject,
    n_trials: int,
    seed: int,
    *,
    camera: Camera | None = None,
    clutter_fraction: float = 0.3,
    switch_fraction: float = 0.15,
    informative_fraction: float = 0.8,
    n_goals: int = 4,
) -> list[Trial]:
    """``n_trials`` reaches of one subject, each in a new scene (deterministic for ``seed``).

    Args:
        subject: who reaches.
        n_trials: number of reaches.
        seed: random seed.
        camera: the observing camera (default :func:`default_camera`).
        clutter_fraction: share of cluttered scenes.
        switch_fraction: share of reaches with a change of mind.
        informative_fraction: share of reaches whose gaze map is centred on the first target.
        n_goals: objects per scene.

    Returns:
        The trials, in order.
    """
    if n_trials < 0 or n_goals < 2:
        raise ParameterError(f"expected n_trials >= 0 and n_goals >= 2, got {n_trials} and {n_goals}")
    rng = np.random.default_rng(seed)
    trials = []
    for _ in range(n_trials):
        cluttered = bool(rng.random() < clutter_fraction)
        goals = make_scene(rng, subject, cluttered=cluttered, n_goals=n_goals)
        goal_index = int(rng.integers(n_goals))
        first = goal_index
        if rng.random() < switch_fraction:
            first = int(rng.choice([i for i in range(n_goals) if i != goal_index]))
        trials.append(simulate_trial(
            subject, goals, goal_index, rng, camera=camera, first_index=first, cluttered=cluttered,
            informative_gaze=bool(rng.random() < informative_fraction),
        ))
    return trials


def training_arrays(trials: Sequence[Trial], camera: Camera | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Network training data from labelled trials (seed Algorithm 2.1, first steps).

    States are the pre-filtered measurements mapped to the robot frame (``x = H^T z``), from
    onset to arrival; each sample is labelled with its trial's goal. The derivative targets
    are the forward differences ``(x_{t+1} - x_t) / Ts`` of those states, i.e. exactly what
    the Euler-discretised model ``x_{t+1} = x_t + Ts W^T sigma(U^T s_t)`` must predict. (The
    seed trains on the pre-filter's velocity and acceleration estimates; on these synthetic
    reaches forward-difference targets gave the model that the Q function can use: measured
    SC1 22/40 against 6/40 with the pre-filter's accelerations, same seeds.)

    Returns:
        ``(states (n, 24), goals (n, 3), derivatives (n, 24))``.
    """
    camera = default_camera() if camera is None else camera
    h = camera.state_measurement_matrix()
    xs, gs, ys = [], [], []
    for trial in trials:
        x = trial.z @ h  # H is orthogonal: x = H^T z
        last = min(trial.arrival, trial.n_frames - 2)
        xs.append(x[trial.onset : last + 1])
        ys.append((x[trial.onset + 1 : last + 2] - x[trial.onset : last + 1]) / FRAME_PERIOD)
        gs.append(np.repeat(trial.goal[None], len(xs[-1]), axis=0))
    return np.vstack(xs), np.vstack(gs), np.vstack(ys)
