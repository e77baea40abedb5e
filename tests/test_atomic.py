"""Atomic writes (mvbench._atomic): a writer that picks its format from the file name."""

import subprocess
import sys

import pytest

from mvbench import _atomic


def test_a_suffixed_temporary_ends_in_the_format_and_becomes_the_target(tmp_path):
    target = tmp_path / "take.c3d"
    with _atomic.atomic_path(target, suffix=".c3d") as tmp:
        assert tmp.name.startswith(".take.c3d.") and tmp.name.endswith(".tmp.c3d") and tmp.exists()
        tmp.write_bytes(b"points")
    assert target.read_bytes() == b"points" and list(tmp_path.iterdir()) == [target]


def test_a_failed_block_leaves_neither_the_target_nor_its_suffixed_temporary(tmp_path):
    with pytest.raises(RuntimeError):
        with _atomic.atomic_path(tmp_path / "v.mp4", suffix=".mp4") as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("encoder failed")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("suffix", ["", ".mp4", ".c3d", ".yml"])
def test_a_dead_writers_suffixed_temporary_is_removed(tmp_path, suffix):
    done = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    stale = tmp_path / f".x.c3d.{int(done.stdout)}-{_atomic.HOST_TAG}.abcd1234.tmp{suffix}"
    stale.write_text("half")
    assert _atomic.remove_stale(tmp_path) == [stale]


def test_move_keeps_the_files_mode(tmp_path):
    src, dst = tmp_path / "a", tmp_path / "b"
    src.write_text("table")
    src.chmod(0o600)
    _atomic.move(src, dst)
    assert dst.read_text() == "table" and (dst.stat().st_mode & 0o777) == 0o600 and not src.exists()


def test_a_killed_writers_staging_folder_is_found_and_removed(tmp_path):
    """A process SIGKILLed inside ``staging_dir`` (calibrate's TOML + report + figures) leaves its
    folder; the next run's remove_stale removes it, and leaves a live writer's alone."""
    code = (
        "import os, signal, sys; from mvbench import _atomic\n"
        "with _atomic.staging_dir(sys.argv[1] + '/calibration.toml') as stage:\n"
        "    (stage / 'figures').mkdir(); (stage / 'figures' / 'a.png').write_bytes(b'png')\n"
        "    (stage / '1_calibration.toml').write_text('half')\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True)
    assert done.returncode == -9, done.stderr
    left = [p for p in tmp_path.iterdir()]
    assert len(left) == 1 and left[0].is_dir() and left[0].name.startswith(".calibration.toml.")
    with _atomic.staging_dir(tmp_path / "calibration.toml") as ours:
        assert _atomic.remove_stale(tmp_path, recursive=False) == left
        assert list(tmp_path.iterdir()) == [ours]
    assert list(tmp_path.iterdir()) == []
