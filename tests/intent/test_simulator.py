"""Properties of the synthetic reaches."""

import numpy as np

from cdsp.intent import simulator as sim


def test_trials_are_deterministic_for_a_seed(subjects):
    """The same seed gives the same measurements; another seed does not."""
    a = sim.simulate_session(subjects[0], 2, seed=5)
    b = sim.simulate_session(subjects[0], 2, seed=5)
    c = sim.simulate_session(subjects[0], 2, seed=6)
    np.testing.assert_array_equal(a[1].z, b[1].z)
    assert a[0].z.shape != c[0].z.shape or not np.allclose(a[0].z, c[0].z)


def test_arm_keeps_its_segment_lengths_and_reaches_the_goal(subjects):
    """Elbow-shoulder and wrist-elbow distances stay the subject's; the palm ends at the goal."""
    subject = subjects[1]
    for trial in sim.simulate_session(subject, 5, seed=3):
        joints = trial.state[:, :12].reshape(-1, 4, 3)
        np.testing.assert_allclose(np.linalg.norm(joints[:, 1] - joints[:, 0], axis=1), subject.upper_arm, atol=1e-6)
        np.testing.assert_allclose(np.linalg.norm(joints[:, 2] - joints[:, 1], axis=1), subject.forearm, atol=1e-6)
        assert np.linalg.norm(trial.palm[trial.arrival] - trial.goal) < 0.01
        assert trial.onset < trial.sphere_entry <= trial.arrival


def test_measurements_are_noisy_camera_frame_states(subjects, camera):
    """z = H x + v with position noise of the camera's order (a centimetre), not zero and not large."""
    trial = sim.simulate_session(subjects[0], 1, seed=4)[0]
    h = camera.state_measurement_matrix()
    error = trial.z[:, :12] - (trial.state @ h.T)[:, :12]
    assert 0.002 < np.sqrt(np.mean(error**2)) < 0.03


def test_sessions_contain_clutter_changes_of_mind_and_misleading_gaze(subjects):
    """A long session has cluttered scenes, changes of mind and misleading gaze maps."""
    trials = sim.simulate_session(subjects[0], 60, seed=7)
    assert any(t.cluttered for t in trials) and not all(t.cluttered for t in trials)
    assert any(t.switch_frame is not None for t in trials)
    assert any(not t.gaze_informative for t in trials) and sum(t.gaze_informative for t in trials) > 30
    for t in trials:
        np.testing.assert_allclose(t.gaze_map.sum(), 1.0)


def test_reaches_last_as_long_as_the_seeds_and_every_subject_can_reach_its_scenes():
    """The nominal subject's reaches without a change of mind last roughly 100-125 frames at 30 Hz (the
    seed's recordings; tolerance 95-130); a short-armed, high-shouldered subject (seed 200's S5) still gets reachable scenes."""
    nominal = sim.default_subjects(1, seed=0)[0]
    lengths = [t.n_frames for t in sim.simulate_session(nominal, 12, seed=3, switch_fraction=0.0)]
    assert min(lengths) >= 95 and max(lengths) <= 130
    short = sim.default_subjects(4, seed=200)[4]
    assert short.reach < nominal.reach
    rng = np.random.default_rng(1)
    for k in range(40):
        goals = sim.make_scene(rng, short, cluttered=k % 3 == 0)
        assert np.all(np.linalg.norm(goals - np.array(short.shoulder), axis=1) < 0.92 * (short.reach + short.lean))
