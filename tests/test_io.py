"""mvbench.io, the public file I/O: TOML errors name the file; writes are atomic."""

from __future__ import annotations

import numpy as np
import pytest

from mvbench import io
from mvbench.errors import InputError


def test_read_toml_reads_and_names_the_file_on_each_failure(tmp_path):
    good = tmp_path / "a.toml"
    good.write_text('x = 1\n[s]\ny = "z"\n')
    assert io.read_toml(good) == {"x": 1, "s": {"y": "z"}}
    bad = tmp_path / "b.toml"
    bad.write_text("[s\n")
    with pytest.raises(InputError, match="invalid TOML") as err:
        io.read_toml(bad)
    assert err.value.path == str(bad)
    binary = tmp_path / "c.toml"
    binary.write_bytes(b"x = '\xff'\n")
    with pytest.raises(InputError) as err:
        io.read_toml(binary)
    assert err.value.path == str(binary)
    with pytest.raises(InputError, match="^.*config file not found$"):
        io.read_toml(tmp_path / "missing.toml", "config file")
    assert io.parse_toml("a = [1, 2]") == {"a": [1, 2]}
    with pytest.raises(io.TOMLDecodeError):
        io.parse_toml("a = ")


def test_a_failed_write_leaves_the_old_file_and_no_temp(tmp_path):
    p = tmp_path / "out.npz"
    io.save_npz(p, a=np.arange(3))
    with pytest.raises(RuntimeError):
        with io.atomic_path(p) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("interrupted")
    assert np.array_equal(np.load(p)["a"], np.arange(3))
    assert [f.name for f in tmp_path.iterdir()] == ["out.npz"]
