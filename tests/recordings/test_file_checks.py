"""Readers refuse what is not a regular file (a FIFO, a device) before opening it: nothing hangs."""

import os
import threading

import numpy as np
import pytest

from cdsp.cli import main
from cdsp.exceptions import RecordingError
from cdsp.recordings import read_bag, read_csv, read_numpy, read_recording

pytestmark = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs (POSIX)")

CSV = "t,x,y\n" + "\n".join(f"{0.1 * i},{1.0 - 0.1 * i},{0.5 - 0.05 * i}" for i in range(11)) + "\n"


class Writer:
    """Feeds a valid CSV into a FIFO once a reader opens it, so that a reader that opens the FIFO
    (the old code) gets a file and returns, instead of hanging the test; a reader that refuses it
    never opens it, and the writer is released at the end."""

    def __init__(self, fifo):
        self.fifo = fifo
        self.thread = threading.Thread(target=self._write, daemon=True)
        self.thread.start()

    def _write(self):
        try:
            with open(self.fifo, "w") as stream:  # blocks until a reader opens the FIFO
                stream.write(CSV)
        except OSError:
            pass

    def release(self):
        descriptor = os.open(self.fifo, os.O_RDONLY | os.O_NONBLOCK)  # lets the blocked writer's open return
        self.thread.join(timeout=10)
        os.close(descriptor)


@pytest.fixture
def fifo(tmp_path):
    def make(name):
        path = tmp_path / name
        os.mkfifo(path)
        writer = Writer(path)
        made.append(writer)
        return path

    made = []
    yield make
    for writer in made:
        writer.release()


@pytest.mark.parametrize(("name", "reader"), [("x.csv", read_csv), ("x.npy", read_numpy), ("x.bag", read_bag),
                                              ("x.csv", read_recording)])  # fmt: skip
def test_a_fifo_is_refused_before_it_is_opened(fifo, name, reader):
    """A FIFO named like a recording is a RecordingError saying what it is, from every reader."""
    path = fifo(name)
    with pytest.raises(RecordingError, match=rf"{name}: a FIFO \(named pipe\), not a regular file") as caught:
        reader(path)
    assert caught.value.path == path


def test_a_ros2_bag_folder_holding_a_fifo_is_refused(tmp_path, fifo):
    """A ROS 2 bag folder is read only when every entry is a regular file."""
    folder = tmp_path / "bag"
    folder.mkdir()
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    fifo("bag/bag_0.db3")
    with pytest.raises(RecordingError, match=r"bag: bag_0.db3 in the bag folder is a FIFO \(named pipe\), not a regular file"):
        read_recording(folder)


def test_the_command_line_refuses_a_fifo_with_exit_code_2(fifo, tmp_path, capsys):
    """``cdsp fit x.csv`` on a FIFO is a one-line error and exit code 2, no model file."""
    path = fifo("x.csv")
    code = main(["fit", str(path), "-o", str(tmp_path / "m.json")])
    err = capsys.readouterr().err
    assert code == 2 and "x.csv: a FIFO (named pipe), not a regular file" in err and "Traceback" not in err
    assert not (tmp_path / "m.json").exists()


def test_regular_files_and_links_to_them_still_read(tmp_path):
    """The check does not refuse what the readers read: a file, and a symbolic link to one."""
    path = tmp_path / "r.csv"
    path.write_text(CSV)
    (tmp_path / "link.csv").symlink_to(path)
    (demo,), _ = read_recording(tmp_path / "link.csv")
    assert np.allclose(demo.x[0], [1.0, 0.5])
