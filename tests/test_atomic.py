import json
import os
import stat

import pytest

from bike8d.atomic import atomic_path, write_json_atomic, write_text_atomic


def test_failed_write_keeps_the_old_file_and_no_temporary(tmp_path):
    p = tmp_path / "a" / "out.json"
    write_json_atomic(p, {"x": 1}, indent=1)
    with pytest.raises(RuntimeError), atomic_path(p) as tmp:
        open(tmp, "w").write("half")
        raise RuntimeError("killed")
    assert json.loads(p.read_text()) == {"x": 1} and os.listdir(p.parent) == ["out.json"]


def test_files_are_world_readable(tmp_path):
    p = tmp_path / "r.md"
    write_text_atomic(p, "hello")
    assert p.read_text() == "hello" and stat.S_IMODE(p.stat().st_mode) == 0o644
