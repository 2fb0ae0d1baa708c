"""Preprocessing steps: each optional, each reported, each doing what it says."""

import numpy as np
import pytest

from cdsp.exceptions import RecordingError
from cdsp.recordings import Preprocessing, Recording, preprocess, read_recordings
from cdsp.recordings.smoothing import rts_smooth
from cdsp.spaces import quaternion as quat


def recording(t, p, q=None, label="r"):
    """A raw recording from arrays."""
    return Recording(path="r.csv", label=label, t=t, position=p, quaternion=q, source="test")


def test_trim_cuts_still_parts_and_keeps_the_goal(motion):
    """Still samples at both ends are cut (one kept each side); the final rest pose stays the goal."""
    t, p, q = motion
    pad = 20
    tt = np.concatenate([np.arange(-pad, 0) * 0.03, t, t[-1] + 0.03 * np.arange(1, pad + 1)])
    pp = np.concatenate([np.repeat(p[:1], pad, 0), p, np.repeat(p[-1:], pad, 0)])
    qq = np.concatenate([np.repeat(q[:1], pad, 0), q, np.repeat(q[-1:], pad, 0)])
    demo, report = preprocess(recording(tt, pp, qq), Preprocessing(trim=True, resample="never"))
    assert demo.n_samples < len(tt) - 2 * pad + 10
    assert np.array_equal(demo.goal_position, p[-1])
    assert "trimmed still parts" in report.steps[-1]


def test_smoothing_removes_noise_and_estimates_velocity():
    """The RTS smoother brings noisy samples closer to the truth and its velocity near the derivative."""
    rng = np.random.default_rng(1)
    t = np.linspace(0.0, 4.0, 400)
    truth = np.column_stack([np.sin(t), 1 - np.cos(t)])
    noisy = truth + 0.01 * rng.standard_normal(truth.shape)
    smooth, velocity = rts_smooth(t, noisy, cutoff_hz=1.5)
    assert np.sqrt(np.mean((smooth - truth) ** 2)) < 0.5 * np.sqrt(np.mean((noisy - truth) ** 2))
    inner = slice(20, -20)
    assert np.abs(velocity[inner] - np.column_stack([np.cos(t), np.sin(t)])[inner]).max() < 0.1
    demo, report = preprocess(recording(t, noisy), Preprocessing(smooth_hz=1.5))
    assert "Kalman/RTS smoothing, cutoff 1.5 Hz" in report.steps[-1]
    assert np.allclose(demo.xdot[:-1], velocity[:-1]) and np.all(demo.xdot[-1] == 0)


def test_normalisation_is_an_explicit_opt_in(motion):
    """Quaternions scaled by 1.1 are refused, or normalised (and reported) when asked."""
    t, p, q = motion
    with pytest.raises(RecordingError, match="r: quaternion at sample 0 is not unit: norm 1.1"):
        preprocess(recording(t, p, 1.1 * q))
    demo, report = preprocess(recording(t, p, 1.1 * q), Preprocessing(normalize_quaternions=True))
    assert np.allclose(demo.quaternion, q)
    assert any("normalised quaternions" in step for step in report.steps)


def test_sign_flips_are_made_continuous_and_counted(motion):
    """q recorded as -q at some samples becomes one continuous sequence, with the flips counted."""
    t, p, q = motion
    flipped = q.copy()
    flipped[10:20] *= -1
    demo, report = preprocess(recording(t, p, flipped))
    assert np.allclose(demo.quaternion, q)
    assert any("2 flip(s)" in step for step in report.steps)


def test_unit_conversion(motion):
    """Positions in cm become metres with a scale of 0.01."""
    t, p, q = motion
    demo, report = preprocess(recording(t, 100 * p, q), Preprocessing(position_scale=0.01))
    assert np.allclose(demo.position, p) and report.steps[0] == "positions scaled by 0.01"


def test_goal_alignment_reports_and_refuses_large_spreads(tmp_path, make_motion):
    """Goals 1 cm apart need alignment; aligned, the spread is reported; 20 cm apart is refused unless allowed."""
    paths = []
    for i, offset in enumerate([(0, 0, 0), (0.01, 0, 0), (0.2, 0, 0)]):
        t, p, q = make_motion(offset=offset)
        np.savez(tmp_path / f"d{i}.npz", t=t, position=p, quaternion_wxyz=q)
        paths.append(tmp_path / f"d{i}.npz")
    with pytest.raises(RecordingError, match="different goals"):
        read_recordings(paths[:2])
    demos, report = read_recordings(paths[:2], align_goals=True)
    assert np.allclose(demos[0].goal_position, demos[1].goal_position)
    assert "position spread 0.005" in report.goals[0] and "aligned" in report.goals[1]
    with pytest.raises(RecordingError, match=r"above the alignment limit .*Raise max_goal_spread \(cdsp fit --max-goal-spread") as caught:
        read_recordings(paths, align_goals=True)
    assert caught.value.index == 2
    demos, _ = read_recordings(paths, align_goals=True, max_goal_spread=float("inf"))
    assert len(demos) == 3


def test_orientation_goals_are_turned_onto_the_mean(motion):
    """Final orientations 0.1 rad apart are turned onto their mean; the positions keep their shape."""
    from cdsp.recordings import check_goals

    t, p, q = motion
    turn = quat.from_rotation_vector([0.0, 0.0, 0.1])
    demos = [preprocess(recording(t, p, q))[0], preprocess(recording(t, p, quat.multiply(turn, q)))[0]]
    with pytest.raises(RecordingError, match="different orientations"):
        check_goals(demos, "pose")
    aligned, lines = check_goals(demos, "pose", align=True)
    assert quat.distance(aligned[0].goal_quaternion, aligned[1].goal_quaternion) < 1e-12
    assert np.array_equal(aligned[1].position, p)
    assert "orientation spread 0.05 rad" in lines[0]


def test_smoother_cutoff_is_the_half_gain_frequency_at_any_rate():
    """A sinusoid at the requested cutoff keeps half its amplitude, at 100 Hz and at 1 kHz."""
    import numpy as np

    from cdsp.recordings.smoothing import rts_smooth

    for rate in (100.0, 1000.0):
        t = np.arange(0.0, 12.0, 1.0 / rate)
        middle = slice(len(t) // 4, 3 * len(t) // 4)
        for frequency, low, high in ((0.5, 0.95, 1.01), (2.0, 0.45, 0.55), (6.0, 0.0, 0.01)):
            y = np.sin(2 * np.pi * frequency * t)[:, None]
            smooth, _ = rts_smooth(t, y, 2.0)
            gain = np.std(smooth[middle]) / np.std(y[middle])
            assert low <= gain <= high, (rate, frequency, gain)


def test_smoothing_keeps_a_shared_goal(tmp_path):
    """Two noisy recordings ending at the same pose still share it after smoothing."""
    import numpy as np

    from cdsp.recordings import read_recordings
    from cdsp.recordings.preprocess import Preprocessing

    rng = np.random.default_rng(3)
    paths = []
    for i in range(2):
        t = np.linspace(0.0, 2.0, 200)
        x = np.stack([np.cos(t) * (2 - t), np.sin(t) * (2 - t)], axis=1) + rng.normal(scale=1e-3, size=(200, 2))
        x[-1] = [0.0, 0.0]
        path = tmp_path / f"r{i}.npz"
        np.savez(path, t=t, x=x)
        paths.append(path)
    demos, _ = read_recordings(paths, preprocessing=Preprocessing(smooth_hz=2.0))
    assert np.allclose(demos[0].x[-1], demos[1].x[-1]) and np.allclose(demos[0].xdot[-1], 0.0)


def test_infinite_timestamps_are_refused(tmp_path):
    import numpy as np
    import pytest

    from cdsp.exceptions import RecordingError
    from cdsp.recordings import read_recording

    t = np.linspace(0.0, 1.0, 50)
    t[20] = np.inf
    path = tmp_path / "inf.npz"
    np.savez(path, t=t, x=np.stack([t, t], axis=1))
    with pytest.raises(RecordingError, match="infinite"):
        read_recording(path)


@pytest.mark.parametrize("column", ["x", "qx"])
def test_values_too_large_for_any_unit_are_refused(tmp_path, column):
    """A corrupted 1e300 in a position or quaternion column is named, not read as the motion's extent."""
    from cdsp.recordings import read_recording

    t = np.linspace(0.0, 1.0, 50)
    columns = {"t": t, "x": 1.0 - t, "y": t**2, "z": 0 * t, "qw": 1 + 0 * t, "qx": 0 * t, "qy": 0 * t, "qz": 0 * t}
    columns[column] = columns[column].copy()
    columns[column][7] = 1e300
    path = tmp_path / "huge.csv"
    np.savetxt(path, np.column_stack(list(columns.values())), delimiter=",", header=",".join(columns), comments="")
    name = "position" if column == "x" else "quaternion"
    with pytest.raises(RecordingError, match=f"{name} holds 1e\\+300 at sample 7 .*beyond 1e\\+12"):
        read_recording(path)


# --- gaps in the clock: an error naming the samples, never a resampling without bound ------------


def _gapped_csv(tmp_path, last_time, n=200, name="gap.csv"):
    """A 200-sample position CSV on a 0.01 s clock whose last timestamp is ``last_time``."""
    t = 0.01 * np.arange(n)
    t[-1] = last_time
    s = np.linspace(0.0, 1.0, n)
    rows = [f"{ti:.17g},{1.0 - si:.17g},{0.5 * (1.0 - si) ** 2:.17g}" for ti, si in zip(t, s)]
    path = tmp_path / name
    path.write_text("t,x,y\n" + "\n".join(rows) + "\n")
    return path


def test_a_gap_far_beyond_the_median_step_is_an_error_naming_the_samples(tmp_path):
    """The last of 200 samples stamped 1000 s (1e5 median steps) is refused, naming the file, samples
    and times; the old reader resampled it to 100 000 samples (and a stamp of 1e7 s to 398 million:
    MemoryError)."""
    path = _gapped_csv(tmp_path, 1000.0)
    with pytest.raises(RecordingError) as caught:
        read_recordings([path])
    message = str(caught.value)
    assert message.startswith("gap.csv: a gap of 998 s between sample 198 (t = 1.98 s) and sample 199 (t = 1000 s)")
    assert "median step 0.01 s (at most 100 accepted)" in message and "max_gap_steps" in message
    assert caught.value.path == path


def test_gaps_within_the_limit_are_resampled_and_the_limit_is_an_option(tmp_path):
    """A gap of 50 median steps is resampled as before; a larger one is kept when the limit is raised
    and the clock is not resampled."""
    (demo,), report = read_recordings([_gapped_csv(tmp_path, 2.48)])
    assert demo.n_samples == 249 and "resampled 200 -> 249 samples" in report.recordings[0].steps[-1]
    options = Preprocessing(max_gap_steps=float("inf"), resample="never")
    (demo,), _ = read_recordings([_gapped_csv(tmp_path, 1000.0)], preprocessing=options)
    assert demo.n_samples == 200 and demo.t[-1] == 1000.0
    with pytest.raises(ValueError, match="max_gap_steps must be a number >= 1"):
        Preprocessing(max_gap_steps=0.5)


def test_resampling_never_grows_a_recording_beyond_a_bounded_multiple(tmp_path, motion):
    """Neither a tiny dt nor an accepted gap makes more than 100 times the samples read: both are
    refused before anything is allocated (the old code made 2 million samples from 60)."""
    t, p, q = motion
    with pytest.raises(RecordingError, match=r"r: a uniform clock of step 1e-06 s over 2 s would make 2e\+06 samples from 60, more than 100 times as many: choose a larger dt"):
        preprocess(recording(t, p, q), Preprocessing(dt=1e-6))
    with pytest.raises(RecordingError, match="more than 100 times as many: choose a larger dt .or fix the gaps"):
        read_recordings([_gapped_csv(tmp_path, 1000.0)], preprocessing=Preprocessing(max_gap_steps=float("inf")))


def test_gap_check_names_samples_as_read_after_dropped_and_merged_ones(motion):
    """Samples dropped (no timestamp) or merged (repeated timestamp) before the check do not shift
    the sample numbers the message names."""
    t, p, q = motion
    t = t.copy()
    t[3] = np.nan  # dropped
    t[6] = t[5]  # merged
    t[-1] = 1e4
    with pytest.raises(RecordingError, match=f"between sample {len(t) - 2} .* and sample {len(t) - 1} "):
        preprocess(recording(t, p, q))
