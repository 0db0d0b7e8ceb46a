import pytest

from monitor.data import atomic_write_text, write_atomic


def test_atomic_writes_leave_a_shared_file_or_nothing(tmp_path):
    target = tmp_path / "out" / "table.json"
    atomic_write_text(target, "{}\n")
    assert target.read_text() == "{}\n" and target.stat().st_mode & 0o777 == 0o644  # mkstemp's 0600 is not kept

    def fail(tmp):
        tmp.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomic(target, fail)
    assert target.read_text() == "{}\n" and [p.name for p in target.parent.iterdir()] == ["table.json"]
