"""Keypoint ``.npz`` files: exact round trip, and one clear InputError per kind of bad content."""

import numpy as np
import pytest

from mvbench import InputError, KeypointSet, read_keypoints, write_keypoints
from mvbench.keypoints import validate


def _kp(T=5, J=70, layout="mhr70", seed=0, with_3d=True):
    rng = np.random.default_rng(seed)
    k = np.concatenate([rng.uniform(0, 1000, (T, J, 2)), rng.uniform(0, 1, (T, J, 1))], -1).astype(np.float32)
    k[1, 3, :2] = np.nan  # a missing detection: NaN coordinates ...
    k[1, 3, 2] = np.nan  # ... may carry NaN confidence
    k[2, 4, 2] = 0.0  # or confidence 0
    return KeypointSet(
        k,
        np.arange(0, 10 * T, 10, dtype=np.int64),
        layout,
        keypoints_3d=rng.normal(0, 500, (T, J, 3)).astype(np.float32) if with_3d else None,
        bbox=rng.uniform(0, 1000, (T, 4)).astype(np.float32),
    )


@pytest.mark.parametrize("compressed", [True, False])
def test_round_trip_is_exact(tmp_path, compressed):
    kp = _kp()
    path = tmp_path / "cam01.npz"
    write_keypoints(path, kp, compressed=compressed)
    back = read_keypoints(path)
    assert (
        back.layout == "mhr70" and back.frame_index.dtype == np.int64 and back.keypoints.dtype == np.float32
    )
    for name in ("keypoints", "frame_index", "keypoints_3d", "bbox"):
        np.testing.assert_array_equal(getattr(back, name), getattr(kp, name))
    assert list(tmp_path.iterdir()) == [path]  # atomic write leaves no temp file behind


def test_optional_keys_absent(tmp_path):
    kp = _kp(with_3d=False)
    kp.bbox = None
    write_keypoints(tmp_path / "a.npz", kp)
    back = read_keypoints(tmp_path / "a.npz")
    assert back.keypoints_3d is None and back.bbox is None


def test_select_frames():
    kp = _kp(T=6)
    sub = kp.select_frames(kp.frame_index % 20 == 0)
    assert sub.frame_index.tolist() == [0, 20, 40] and sub.keypoints.shape == (3, 70, 3) and len(sub) == 3
    np.testing.assert_array_equal(sub.keypoints_3d, kp.keypoints_3d[::2])


def _bad(change):
    kp = _kp()
    change(kp)
    return kp


BAD = {
    "unknown layout": lambda k: setattr(k, "layout", "smpl24"),
    "has 308 keypoints but": lambda k: setattr(k, "layout", "goliath308"),
    "not strictly increasing": lambda k: k.frame_index.__setitem__(3, 10),
    "NaN confidence": lambda k: k.keypoints.__setitem__((0, 0, 2), np.nan),
    "outside \\[0, 1\\]": lambda k: k.keypoints.__setitem__((0, 0, 2), 1.5),
    "infinite": lambda k: k.keypoints.__setitem__((0, 0, 0), np.inf),
    "'frame_index' must be": lambda k: setattr(k, "frame_index", k.frame_index[:-1]),
    "'keypoints_3d' has": lambda k: setattr(k, "keypoints_3d", k.keypoints_3d[:-1]),
    "'keypoints_3d' must be": lambda k: setattr(k, "keypoints_3d", k.keypoints_3d[:, :10]),
}


@pytest.mark.parametrize("problem", sorted(BAD))
def test_each_validation_rule(tmp_path, problem):
    kp = _bad(BAD[problem])
    with pytest.raises(InputError, match=problem) as exc:
        validate(kp, tmp_path / "x.npz")
    assert exc.value.path == str(tmp_path / "x.npz")
    # the writer refuses it too, and the reader rejects a file that holds it
    with pytest.raises(InputError, match=problem):
        write_keypoints(tmp_path / "x.npz", kp)
    write_keypoints(tmp_path / "y.npz", kp, check=False)
    with pytest.raises(InputError, match=problem) as exc:
        read_keypoints(tmp_path / "y.npz")
    assert exc.value.path == str(tmp_path / "y.npz")


def test_unreadable_and_incomplete_files(tmp_path):
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip file at all")
    with pytest.raises(InputError, match="unreadable") as exc:
        read_keypoints(garbage)
    assert exc.value.path == str(garbage)
    np.savez(tmp_path / "partial.npz", keypoints=np.zeros((1, 70, 3), np.float32))
    with pytest.raises(InputError, match="missing key"):
        read_keypoints(tmp_path / "partial.npz")
    with pytest.raises(InputError, match="not found"):
        read_keypoints(tmp_path / "absent.npz")
