"""Random malformed bytes given to the readers raise only cdsp's RecordingError."""

import string

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cdsp.exceptions import RecordingError
from cdsp.recordings import read_recording

_SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

_CSV_ALPHABET = string.digits + ",.-e\n tqxyzwnaNI#"


def _read_or_recording_error(path, **options):
    try:
        read_recording(path, **options)
    except RecordingError as exc:
        assert exc.path is not None and str(exc)


@_SETTINGS
@given(text=st.one_of(st.text(alphabet=_CSV_ALPHABET, max_size=300), st.binary(max_size=200).map(lambda b: b.decode("latin-1"))))
def test_random_csv_text(tmp_path, text):
    """Random CSV-like text (or random bytes) either reads or raises RecordingError."""
    path = tmp_path / "fuzz.csv"
    path.write_text("t,x,y\n" + text, encoding="utf-8", errors="surrogateescape")
    _read_or_recording_error(path)


@_SETTINGS
@given(cut=st.integers(min_value=0, max_value=10_000), noise=st.binary(min_size=1, max_size=64), where=st.integers(0, 10_000))
def test_corrupted_bags(tmp_path, write_bag, motion, cut, noise, where):
    """A ROS 1 bag truncated and overwritten with random bytes either reads or raises RecordingError."""
    t, p, q = motion
    clean = tmp_path / "clean.bag"
    if not clean.exists():
        write_bag(clean, {"/pose": ("PoseStamped", t, p, q)}, ros=1)
    data = bytearray(clean.read_bytes())
    data = data[: max(1, len(data) - cut)]
    at = where % len(data)
    data[at : at + len(noise)] = noise
    path = tmp_path / "fuzz.bag"
    path.write_bytes(bytes(data))
    _read_or_recording_error(path)


@_SETTINGS
@given(data=st.binary(max_size=400))
def test_random_ros2_bag_files(tmp_path, data):
    """A ROS 2 bag folder whose database is random bytes raises RecordingError."""
    folder = tmp_path / "bag2"
    folder.mkdir(exist_ok=True)
    (folder / "metadata.yaml").write_bytes(data[:200])
    (folder / "bag2.db3").write_bytes(data[200:])
    _read_or_recording_error(folder)
