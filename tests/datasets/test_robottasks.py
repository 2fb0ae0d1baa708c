"""Loading the recorded robottasks poses (skipped when the shared data folder is absent)."""

from pathlib import Path

import numpy as np
import pytest

from cdsp.datasets.robottasks import ROBOTTASKS, load_robottasks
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
    with pytest.raises(DemonstrationError, match="unknown robottasks task"):
        load_robottasks(tmp_path, "juggling")
    with pytest.raises(DemonstrationError, match="no such file"):
        load_robottasks(tmp_path, "pouring")
    np.save(tmp_path / "pouring.npy", np.zeros((2, 10, 6)))
    with pytest.raises(DemonstrationError, match=r"\(demonstrations, samples, 7\)"):
        load_robottasks(tmp_path, "pouring")
