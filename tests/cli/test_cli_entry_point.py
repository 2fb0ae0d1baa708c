"""The command line's top-level handler: cdsp errors are one line and exit 2; a bug shows as a bug."""

from __future__ import annotations

import cdsp.io
from cdsp.cli import main
from cdsp.exceptions import ParameterError


def test_a_cdsp_error_is_one_line_and_exit_2(monkeypatch, tmp_path, capsys):
    """However many lines its message has, a CdspError is reported on one line, without a traceback."""

    def refuse(path):
        raise ParameterError("the model\n  is not usable:\n  it says why")

    monkeypatch.setattr(cdsp.io, "load", refuse)
    assert main(["info", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err
    assert err == "cdsp info: error: the model is not usable: it says why\n"


def test_an_internal_error_shows_its_traceback_and_exits_70(monkeypatch, tmp_path, capsys):
    """An exception that is not the toolkit's own is a bug: traceback, a line saying so, exit 70 (not 1 or 2)."""

    def broken(path):
        return {}["no such key"]

    monkeypatch.setattr(cdsp.io, "load", broken)
    assert main(["info", str(tmp_path / "m.json")]) == 70
    err = capsys.readouterr().err
    assert "Traceback" in err and "KeyError: 'no such key'" in err
    assert err.strip().splitlines()[-1].startswith("cdsp info: internal error (a bug in cdsp")
