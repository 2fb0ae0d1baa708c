"""The real robottasks recordings load through the readers and fit end to end from the command line."""

from pathlib import Path

import numpy as np
import pytest

from cdsp.cli import main
from cdsp.io import load
from cdsp.recordings import Preprocessing, UniformClock, read_recording

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "robottasks"

pytestmark = pytest.mark.skipif(
    not DATA.is_dir(), reason=f"the shared robottasks data are not at {DATA} (../shared/data from the repo root)"
)

TASKS = ("openbox", "pouring", "bottle2shelf")
ROBOTTASKS = ["--columns", "px,py,pz,qw,qx,qy,qz", "--duration", "10", "--convert-units", "cm:m"]


@pytest.mark.parametrize("task", TASKS)
def test_robottasks_load_as_declared_npy(task):
    """Each file gives 9 pose demonstrations of 1000 samples over 10 s, in metres, unit quaternions."""
    demos, report = read_recording(
        DATA / f"{task}.npy", columns="px,py,pz,qw,qx,qy,qz", clock=UniformClock(duration_s=10.0),
        preprocessing=Preprocessing(position_scale=0.01), kind="pose", align_goals=True,
    )
    raw = np.load(DATA / f"{task}.npy")
    assert len(demos) == 9 and all(d.n_samples == 1000 for d in demos)
    assert demos[0].duration == pytest.approx(10.0)
    assert np.allclose(demos[4].position, 0.01 * raw[4, :, :3])
    assert "orientation spread" in report.goals[0]


@pytest.mark.parametrize("task", TASKS)
def test_robottasks_smoothed_velocities_pass_the_velocity_check(task):
    """The real recordings, smoothed (velocities from the Kalman/RTS smoother, not differentiated),
    pass the check that velocities follow the positions, with a wide margin."""
    from cdsp.data.demonstration import VELOCITY_RTOL, velocity_mismatch

    demos, _ = read_recording(
        DATA / f"{task}.npy", columns="px,py,pz,qw,qx,qy,qz", clock=UniformClock(duration_s=10.0),
        preprocessing=Preprocessing(position_scale=0.01, smooth_hz=2.0), kind="position",
    )
    assert len(demos) == 9
    assert max(velocity_mismatch(d.t, d.x, d.xdot)[0] for d in demos) < 1e-3 < VELOCITY_RTOL


def test_robottasks_fit_pose_from_the_command_line(tmp_path, capsys):
    """``cdsp fit pouring.npy --kind pose`` (few components) writes a certified pose model; info describes it."""
    out = tmp_path / "pouring.json"
    code = main(["fit", str(DATA / "pouring.npy"), *ROBOTTASKS, "--kind", "pose", "--align-goals",
                 "--components", "3", "--trim", "-o", str(out)])  # fmt: skip
    captured = capsys.readouterr()
    assert code == 0, captured.err
    model = load(out)
    assert model.certified_margin < 0
    assert np.allclose(model.goal_position, 0.01 * np.load(DATA / "pouring.npy")[0, -1, :3])
    assert "trimmed still parts" in captured.out and "orientation lmi_max_eig" in captured.out
    assert main(["info", str(out)]) == 0
    info = capsys.readouterr().out
    assert "kind                          pose" in info and "9 demonstration(s)" in info


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_robottasks_fit_every_task_with_defaults(tmp_path, capsys, task):
    """Every task fits with the default hyper-parameters, smoothed and trimmed; both parts certified."""
    out = tmp_path / f"{task}.json"
    code = main(["fit", str(DATA / f"{task}.npy"), *ROBOTTASKS, "--kind", "pose", "--align-goals",
                 "--trim", "--smooth", "2", "-o", str(out)])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    assert load(out).certified_margin < 0
