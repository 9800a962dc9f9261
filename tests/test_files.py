"""clao.files.write_atomic, the one atomic write every file clao writes goes through: the
file appears whole or not at all, a failed write leaves the old file and no temporary file,
and the mode is what open() would give."""
from __future__ import annotations

import os
import stat

import pytest

from clao.files import write_atomic, write_text_atomic


def test_writes_whole_and_leaves_nothing_beside(tmp_path):
    target = tmp_path / "a.json"
    assert write_atomic(target, lambda t: open(t, "w").write("{}")) == target
    assert target.read_text() == "{}"
    write_text_atomic(target, "[1, 2]")
    assert target.read_text() == "[1, 2]"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_a_failed_write_keeps_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "report.json"
    target.write_text("old")

    def half(tmp):
        with open(tmp, "w") as fh:
            fh.write("half of a ")
        raise KeyboardInterrupt           # Ctrl-C mid-write: BaseException, not Exception

    with pytest.raises(KeyboardInterrupt):
        write_atomic(target, half)
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.json"]
    with pytest.raises(ZeroDivisionError):
        write_atomic(tmp_path / "new.npy", lambda t: 1 / 0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.json"]


@pytest.mark.skipif(os.name != "posix", reason="POSIX file modes")
def test_the_mode_is_what_open_would_give(tmp_path):
    plain = tmp_path / "plain"
    plain.write_text("x")
    atomic = write_text_atomic(tmp_path / "atomic", "x")
    assert stat.S_IMODE(atomic.stat().st_mode) == stat.S_IMODE(plain.stat().st_mode)
