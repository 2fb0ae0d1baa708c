"""CSV recordings: header-named columns, declared layouts, and clear errors for bad files."""

import numpy as np
import pytest

from cdsp import Demonstration, PoseDemonstration
from cdsp.exceptions import RecordingError
from cdsp.recordings import Preprocessing, UniformClock, read_csv, read_recording
from cdsp.spaces import quaternion as quat


def write_csv(path, header, table, fmt="%.17g"):
    """Write a CSV file with a header line."""
    np.savetxt(path, table, delimiter=",", header=header, comments="", fmt=fmt)
    return path


def test_pose_csv_round_trip(tmp_path, motion):
    """A pose CSV written with a named header reads back as the same demonstration."""
    t, p, q = motion
    path = write_csv(tmp_path / "reach.csv", "t,px,py,pz,qw,qx,qy,qz", np.column_stack([t, p, q]))
    (demo,), report = read_recording(path)
    assert isinstance(demo, PoseDemonstration)
    assert np.array_equal(demo.t, t) and np.array_equal(demo.position, p)
    assert np.allclose(demo.quaternion, q, atol=1e-15)
    assert report.kind == "pose" and "t,px,py,pz,qw,qx,qy,qz" in report.recordings[0].source


def test_xyzw_order_is_read_from_the_names(tmp_path, motion):
    """ROS-style names in x, y, z, w order give the same quaternions as w-first ones."""
    t, p, q = motion
    header = "time,position.x,position.y,position.z,orientation.x,orientation.y,orientation.z,orientation.w"
    path = write_csv(tmp_path / "ros.csv", header, np.column_stack([t, p, quat.to_xyzw(q)]))
    (demo,), _ = read_recording(path)
    assert np.allclose(demo.quaternion, q, atol=1e-15)


def test_numbered_quaternion_columns_need_a_declared_order(tmp_path, motion):
    """q0..q3 columns are refused until the order is declared, then read in that order."""
    t, p, q = motion
    path = write_csv(tmp_path / "q.csv", "t,x,y,z,q0,q1,q2,q3", np.column_stack([t, p, quat.to_xyzw(q)]))
    with pytest.raises(RecordingError, match=r"q\.csv: .*declare the quaternion order"):
        read_csv(path)
    recording = read_csv(path, quaternion_order="xyzw")
    assert np.allclose(recording.quaternion, q, atol=1e-15)


def test_declared_order_conflicting_with_the_header_is_an_error(tmp_path, motion):
    """Named w-first columns with a declared xyzw order are refused, not silently reordered."""
    t, p, q = motion
    path = write_csv(tmp_path / "c.csv", "t,px,py,pz,qw,qx,qy,qz", np.column_stack([t, p, q]))
    with pytest.raises(RecordingError, match="order wxyz, but quaternion order xyzw was declared"):
        read_csv(path, quaternion_order="xyzw")


def test_position_csv_with_ignored_text_column_and_ms_time(tmp_path):
    """Unknown columns (e.g. a frame id) are ignored and reported; a [ms] unit in the header is used."""
    lines = ["t [ms],frame,x,y"] + [f"{10 * i},base,{i * 1.0},{i * i * 0.5}" for i in range(20)]
    path = tmp_path / "pos.csv"
    path.write_text("\n".join(lines) + "\n")
    (demo,), report = read_recording(path)
    assert isinstance(demo, Demonstration) and demo.dim == 2
    assert np.allclose(demo.t, 0.01 * np.arange(20))
    assert "ignored frame" in report.recordings[0].source


def test_headerless_pose_csv_needs_declared_columns(tmp_path, motion):
    """An 8-column file without a header says how to declare its columns; declared, it reads."""
    t, p, q = motion
    path = tmp_path / "bare.csv"
    np.savetxt(path, np.column_stack([t, p, q]), delimiter=",")
    with pytest.raises(RecordingError, match="no header line and no declared columns for 8 columns"):
        read_csv(path)
    assert read_csv(path, columns="t,px,py,pz,qw,qx,qy,qz").n_samples == len(t)


def test_no_time_column_needs_a_clock(tmp_path, motion):
    """Without a time column a clock must be declared; with one the times are uniform."""
    _, p, q = motion
    path = write_csv(tmp_path / "notime.csv", "px,py,pz,qw,qx,qy,qz", np.column_stack([p, q]))
    with pytest.raises(RecordingError, match="no time column"):
        read_csv(path)
    recording = read_csv(path, clock=UniformClock(rate_hz=50.0))
    assert np.allclose(np.diff(recording.t), 0.02)


@pytest.mark.parametrize(
    ("text", "fragments"),
    [
        ("t,x,y\n0,1,2\n0.1,2,3\n0.2,3", ["line 4: expected 3 values", "got 2", "truncated"]),
        ("t,x,y\n0,1,2\n0.1,2,3,4\n0.2,3,4\n", ["line 3: expected 3 values (t,x,y), got 4"]),
        ("t,x,y\n0,1,2\n0.1,nan,3\n0.2,3,4\n", ["line 3, column 'x'", "NaN"]),
        ("t,x,y\n0,1,2\n0.1,,3\n0.2,3,4\n", ["line 3, column 'x': empty value"]),
        ("t,x,y\n0,1,2\n0.1,abc,3\n0.2,3,4\n", ["line 3, column 'x': not a number"]),
        ("t,x,y\n0,1,2\n", ["single-sample recording"]),
        ("t,x,y\n", ["header but no data rows"]),
        ("", ["holds no data"]),
        ("t,x,y\n0,1,2\n0.2,2,3\n0.1,3,4\n", ["time runs backwards", "sample 2"]),
        ("t,px,py,pz,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n1,1,1,1,0.5,0.5,0.5,0.6\n", ["not unit", "sample 1", "column order"]),
        ("t,x\n0,1\n1,2\n", ["expected position columns x,y or x,y,z"]),
    ],
)
def test_bad_csv_files_get_clear_errors(tmp_path, text, fragments):
    """Truncated, wrong-width, NaN, non-monotone, non-unit and single-sample files name the file and the problem."""
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(RecordingError) as caught:
        read_recording(path)
    message = str(caught.value)
    assert message.startswith("bad.csv") or "bad.csv" in message
    assert caught.value.path is not None and caught.value.path.name == "bad.csv"
    for fragment in fragments:
        assert fragment in message, message


def test_binary_file_is_not_csv(tmp_path):
    """Bytes that are not UTF-8 text are refused as such."""
    path = tmp_path / "blob.csv"
    path.write_bytes(bytes(range(256)))
    with pytest.raises(RecordingError, match="blob.csv: not a CSV text file"):
        read_csv(path)


def test_missing_duplicated_and_uneven_timestamps_are_resampled(tmp_path, motion):
    """Empty time cells are dropped, repeated times merged, and the uneven clock made uniform; all reported."""
    t, p, q = motion
    table = np.column_stack([t, p, q])
    rows = [",".join(f"{v:.17g}" for v in row) for row in table]
    rows[10] = "," + rows[10].split(",", 1)[1]  # missing timestamp
    rows.insert(20, rows[20])  # a repeated sample
    del rows[30:35]  # a gap
    path = tmp_path / "uneven.csv"
    path.write_text("t,px,py,pz,qw,qx,qy,qz\n" + "\n".join(rows) + "\n")
    (demo,), report = read_recording(path)
    steps = "\n".join(report.recordings[0].steps)
    assert "dropped 1 sample(s) without a timestamp" in steps
    assert "merged 1 sample(s)" in steps
    assert "resampled" in steps and "uneven clock" in steps
    assert np.allclose(np.diff(demo.t), np.diff(demo.t)[0])
    assert np.allclose(demo.position[-1], p[-1]) and demo.duration == pytest.approx(t[-1])
    with pytest.raises(RecordingError, match="no timestamp"):
        read_recording(path, preprocessing=Preprocessing(resample="never"))


def test_numeric_columns_without_a_role_are_an_error_naming_them_and_the_subset_option(tmp_path):
    """A header t,x1,...,x7 is 7 coordinates: learning 3 of them silently is refused, naming x4..x7 and
    the column list that asks for the subset; with that list the subset reads (the old reader learned
    x1..x3 and only listed x4..x7 as ignored)."""
    t = np.linspace(0.0, 2.0, 50)
    table = np.column_stack([t] + [(k + 1) * np.cos(t + k) for k in range(7)])
    path = write_csv(tmp_path / "seven.csv", "t," + ",".join(f"x{k + 1}" for k in range(7)), table)
    with pytest.raises(RecordingError) as caught:
        read_recording(path)
    message = str(caught.value)
    assert message.startswith("seven.csv: column(s) x4,x5,x6,x7 hold numbers but are not read")
    assert "columns='t,x1,x2,x3,_,_,_,_' (cdsp fit --columns t,x1,x2,x3,_,_,_,_)" in message
    (demo,), report = read_recording(path, columns="t,x1,x2,x3,_,_,_,_")
    assert demo.dim == 3 and np.allclose(demo.x, table[:, 1:4])
    assert "ignored _,_,_,_" in report.recordings[0].source


def test_velocity_columns_are_declared_data_too(tmp_path):
    """vx,vy next to x,y are numbers the reader does not use (velocities come from the positions): an
    error, until they are skipped explicitly."""
    t = np.linspace(0.0, 1.0, 30)
    table = np.column_stack([t, np.cos(t), np.sin(t), -np.sin(t), np.cos(t)])
    path = write_csv(tmp_path / "v.csv", "t,x,y,vx,vy", table)
    with pytest.raises(RecordingError, match=r"column\(s\) vx,vy hold numbers"):
        read_recording(path)
    assert read_recording(path, columns="t,x,y,_,_")[0][0].dim == 2
