"""NumPy recordings: a declared layout and clock for stacks, named arrays in .npz."""

import numpy as np
import pytest

from cdsp.exceptions import RecordingError
from cdsp.recordings import UniformClock, read_numpy, read_recording
from cdsp.spaces import quaternion as quat


def test_stack_with_declared_columns_and_clock(tmp_path, motion):
    """A (n_demos, n, 7) stack without time reads as n_demos recordings on the declared clock."""
    _, p, q = motion
    stack = np.stack([np.column_stack([p, q]) for _ in range(3)])
    np.save(tmp_path / "stack.npy", stack)
    demos, report = read_recording(tmp_path / "stack.npy", columns="px,py,pz,qw,qx,qy,qz", clock=UniformClock(duration_s=4.0))
    assert len(demos) == 3 and [d.label for d in demos] == ["stack.npy[0]", "stack.npy[1]", "stack.npy[2]"]
    assert demos[1].duration == pytest.approx(4.0)
    assert np.array_equal(demos[2].position, p) and np.allclose(demos[2].quaternion, q, atol=1e-15)
    assert "declared clock 4 s per recording" in report.recordings[0].source


def test_npz_named_arrays_round_trip(tmp_path, motion):
    """An .npz with t, position and quaternion_xyzw gives the same pose demonstration."""
    t, p, q = motion
    np.savez(tmp_path / "named.npz", t=t, position=p, quaternion_xyzw=quat.to_xyzw(q))
    (demo,), _ = read_recording(tmp_path / "named.npz")
    assert np.array_equal(demo.t, t) and np.array_equal(demo.position, p)
    assert np.allclose(demo.quaternion, q, atol=1e-15)
    np.savez(tmp_path / "plain.npz", t=t, position=p, quaternion=q)
    with pytest.raises(RecordingError, match="does not say which component is the scalar"):
        read_numpy(tmp_path / "plain.npz")
    assert np.allclose(read_numpy(tmp_path / "plain.npz", quaternion_order="wxyz")[0].quaternion, q)


@pytest.mark.parametrize(
    ("array", "options", "fragment"),
    [
        (np.zeros((10, 7)), {}, "declare the columns"),
        (np.zeros((10, 7)), {"columns": "px,py,pz,qw,qx,qy,qz"}, "declare a clock"),
        (np.zeros((10, 6)), {"columns": "px,py,pz,qw,qx,qy,qz", "clock": UniformClock(rate_hz=10)}, "are 7, the array has 6"),
        (np.zeros((1, 4)), {}, "single-sample recording"),
        (np.array([[0.0, 1, 2], [np.nan, 1, 2], [0.2, np.nan, 3]]), {}, "position holds NaN at sample 2"),
        (np.array(["a", "b"]), {}, "expected an array of numbers"),
    ],
)
def test_bad_numpy_files(tmp_path, array, options, fragment):
    """Undeclared layouts, missing clocks, wrong widths, NaN and text arrays name the file and the problem."""
    np.save(tmp_path / "bad.npy", array)
    with pytest.raises(RecordingError, match="bad.npy") as caught:
        read_recording(tmp_path / "bad.npy", **options)
    assert fragment in str(caught.value)


def test_truncated_npy(tmp_path, motion):
    """A truncated .npy is a RecordingError, not a numpy traceback."""
    t, p, _ = motion
    np.save(tmp_path / "cut.npy", np.column_stack([t, p]))
    data = (tmp_path / "cut.npy").read_bytes()
    (tmp_path / "cut.npy").write_bytes(data[:-100])
    with pytest.raises(RecordingError, match=r"cut.npy: the header declares shape \(60, 4\) \(1920 bytes\) but the file holds 1820: truncated or corrupt"):
        read_numpy(tmp_path / "cut.npy")


def test_declared_columns_without_a_role_are_an_error(tmp_path, motion):
    """A declared column list with a name no role reads (here ``speed``) is refused: every column of an
    array is data; ``_`` skips it explicitly."""
    t, p, _ = motion
    np.save(tmp_path / "extra.npy", np.column_stack([t, p, np.linalg.norm(p, axis=1)]))
    with pytest.raises(RecordingError, match=r"extra.npy: column\(s\) speed hold numbers but are not read.*columns='t,px,py,pz,_'"):
        read_recording(tmp_path / "extra.npy", columns="t,px,py,pz,speed")
    (demo,), _ = read_recording(tmp_path / "extra.npy", columns="t,px,py,pz,_")
    assert demo.dim == 3


def test_npz_arrays_that_are_not_read_are_an_error(tmp_path, motion):
    """An archive with t, position and an 'xdot' array is refused naming xdot (the old reader
    dropped it silently)."""
    t, p, _ = motion
    np.savez(tmp_path / "v.npz", t=t, position=p, xdot=np.gradient(p, t, axis=0))
    with pytest.raises(RecordingError, match=r"v.npz: array\(s\) 'xdot' are not read"):
        read_recording(tmp_path / "v.npz")


def test_arrays_larger_than_the_file_allows_are_refused_before_loading(tmp_path):
    """A .npy header declaring 48 GB in an 800-byte file, and a compressed archive expanding 1000
    times, are refused from their headers: nothing is allocated (the old reader tried to allocate
    the 48 GB)."""
    with open(tmp_path / "big.npy", "wb") as stream:
        np.lib.format.write_array_header_1_0(stream, {"descr": "<f8", "fortran_order": False, "shape": (2_000_000_000, 3)})
        stream.write(b"\0" * 800)
    with pytest.raises(RecordingError, match=r"big.npy: the header declares shape \(2000000000, 3\) \(48000000000 bytes\) but the file holds 800"):
        read_recording(tmp_path / "big.npy")
    n = 2_000_000
    np.savez_compressed(tmp_path / "bomb.npz", t=np.zeros(n), x=np.zeros((n, 2)))
    with pytest.raises(RecordingError, match=r"bomb.npz: the arrays would take 45.78 MiB from a file of .* more than 100 times its size"):
        read_recording(tmp_path / "bomb.npz")
