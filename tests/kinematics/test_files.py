"""kinematics/files.py: the one atomic writer (issue 12: there were five)."""

import os

import pytest

from kinematics import ConfigError
from kinematics.files import atomic_path, write_atomic


def test_text_and_bytes_land_whole_and_readable_by_others(tmp_path):
    write_atomic(tmp_path / "a.yaml", "name: ä\n")
    write_atomic(tmp_path / "b.bin", b"\x00\xff")
    assert (tmp_path / "a.yaml").read_text(encoding="utf-8") == "name: ä\n"
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\xff"
    assert os.stat(tmp_path / "a.yaml").st_mode & 0o777 == 0o644
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.yaml", "b.bin"]


def test_a_failing_writer_keeps_the_old_file_and_leaves_nothing(tmp_path):
    target = tmp_path / "plot.png"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            assert tmp.parent == tmp_path and tmp.suffix == ".png"
            tmp.write_bytes(b"half")
            raise RuntimeError("the writer failed")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["plot.png"]


def test_a_missing_folder_is_one_line_naming_the_path(tmp_path):
    with pytest.raises(ConfigError) as err:
        write_atomic(tmp_path / "no" / "rig.yaml", "x")
    assert err.value.problems == [f"{tmp_path / 'no' / 'rig.yaml'}: folder {tmp_path / 'no'} does not exist; "
                                  "create it first or choose another path"]
