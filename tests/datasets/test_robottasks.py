"""Loading the recorded robottasks poses (skipped when the shared data folder is absent)."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from cdsp.datasets.robottasks import ROBOTTASKS, find_robottasks, load_robottasks
from cdsp.exceptions import DemonstrationError

DATA = Path(__file__).resolve().parents[3] / "shared" / "data" / "robottasks"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"robottasks data not found at {DATA} (../shared/data is only on developer and CI machines)")


@needs_data
@pytest.mark.parametrize("task", ROBOTTASKS)
def test_tasks_load_on_a_ten_second_clock(task):
    demos = load_robottasks(DATA, task)
    assert len(demos) == 9
    for demo in demos:
        assert demo.n_samples == 1000
        assert demo.duration == pytest.approx(10.0)
        np.testing.assert_allclose(demo.goal_position, demos[0].goal_position)


def test_bad_names_and_files_are_reported(tmp_path):
    with pytest.raises(DemonstrationError, match="no such file"):
        load_robottasks(tmp_path, "juggling")
    with pytest.raises(DemonstrationError, match="no such file"):
        load_robottasks(tmp_path, "pouring")
    with pytest.raises(DemonstrationError, match="expected the name of a <task>.npy file"):
        load_robottasks(tmp_path, "../pouring")
    np.save(tmp_path / "pouring.npy", np.zeros((2, 10, 6)))
    with pytest.raises(DemonstrationError, match=r"\(demonstrations, samples, 7\)"):
        load_robottasks(tmp_path, "pouring")
    (tmp_path / "empty.npy").write_bytes(b"")
    with pytest.raises(DemonstrationError, match="the file is empty"):
        load_robottasks(tmp_path, "empty")
    (tmp_path / "text.npy").write_text("not an array")
    with pytest.raises(DemonstrationError, match="cannot read"):
        load_robottasks(tmp_path, "text")
    np.save(tmp_path / "none.npy", np.zeros((0, 10, 7)))
    with pytest.raises(DemonstrationError, match="at least one demonstration"):
        load_robottasks(tmp_path, "none")
    poses = np.tile([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], (2, 10, 1))
    poses[1, 4, 0] = np.nan
    np.save(tmp_path / "nan.npy", poses)
    with pytest.raises(DemonstrationError, match="demonstration 1, sample 4 is not finite"):
        load_robottasks(tmp_path, "nan")


def test_any_recording_of_the_format_is_a_task(tmp_path):
    """A recording under another name loads as the known ones do; a folder lists the public tasks first."""
    rng = np.random.default_rng(0)
    poses = np.concatenate([np.cumsum(rng.normal(size=(3, 20, 3)), axis=1), np.tile([1.0, 0, 0, 0], (3, 20, 1))], axis=2)
    for name in ("wiping", "pouring", "assembly"):
        np.save(tmp_path / f"{name}.npy", poses)
    (tmp_path / "notes.txt").write_text("not a recording")
    assert find_robottasks(tmp_path) == ["pouring", "assembly", "wiping"]
    demos = load_robottasks(tmp_path, "wiping")
    assert [d.label for d in demos] == ["wiping[0]", "wiping[1]", "wiping[2]"]
    np.testing.assert_allclose(demos[2].position, poses[2, :, :3])
    assert demos[0].duration == pytest.approx(10.0)


def test_a_folder_without_recordings_is_reported(tmp_path):
    with pytest.raises(DemonstrationError, match="no such folder"):
        find_robottasks(tmp_path / "missing")
    with pytest.raises(DemonstrationError, match="no recordings"):
        find_robottasks(tmp_path)


@needs_data
def test_a_copy_under_another_name_loads_the_same_demonstrations(tmp_path):
    shutil.copy(DATA / "openbox.npy", tmp_path / "my_task.npy")
    copy, known = load_robottasks(tmp_path, "my_task"), load_robottasks(DATA, "openbox")
    assert len(copy) == len(known) == 9
    for a, b in zip(copy, known):
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.quaternion, b.quaternion)
