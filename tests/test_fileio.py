"""twin.fileio and monitor's copy of it (monitor never imports twin) behave the same."""

from __future__ import annotations

import hashlib
import inspect
import os
import stat

import pytest

import monitor.fileio
import twin.fileio

COPIES = (twin.fileio, monitor.fileio)


def _public(module) -> dict[str, str]:
    """Public names -> source, less the module docstring that says which copy it is."""
    return {
        name: inspect.getsource(value) if callable(value) else repr(value)
        for name, value in vars(module).items()
        if not name.startswith("_") and getattr(value, "__module__", module.__name__) == module.__name__
    }


def test_the_copies_define_the_same_code():
    assert _public(twin.fileio) == _public(monitor.fileio)


@pytest.mark.parametrize("fileio", COPIES, ids=lambda m: m.__name__)
def test_atomic_write_creates_folders_and_leaves_no_temporary(tmp_path, fileio):
    target = tmp_path / "new" / "folder" / "file.bin"
    fileio.atomic_write(target, b"\x00\x01")
    fileio.atomic_write(target.with_suffix(".txt"), "text é")
    assert target.read_bytes() == b"\x00\x01" and target.with_suffix(".txt").read_text() == "text é"
    assert stat.S_IMODE(target.stat().st_mode) == fileio.file_mode()
    assert sorted(p.name for p in target.parent.iterdir()) == ["file.bin", "file.txt"]
    assert fileio.file_sha256(target) == hashlib.sha256(b"\x00\x01").hexdigest()


@pytest.mark.parametrize("fileio", COPIES, ids=lambda m: m.__name__)
def test_a_failed_write_leaves_the_old_file(tmp_path, fileio):
    target = tmp_path / "out.json"
    fileio.atomic_write_json(target, {"a": 1})
    with pytest.raises(RuntimeError, match="mid-write"), fileio.atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("mid-write")
    assert target.read_text() == '{\n "a": 1\n}\n'
    assert os.listdir(tmp_path) == ["out.json"]
