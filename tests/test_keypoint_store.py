"""Reading only the scored frames (memory-mapped npz members) and the packed keypoint form."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

from mvbench import InputError, KeypointSet, read_keypoints, write_keypoints
from mvbench import _packing, io


def _kp(T=50, J=308, seed=0, with_3d=True) -> KeypointSet:
    rng = np.random.default_rng(seed)
    k = np.empty((T, J, 3), np.float32)
    k[..., 0] = rng.uniform(300, 1250, (T, J))  # spans < 1024 px: on the grid
    k[..., 1] = rng.uniform(100, 900, (T, J))
    k[..., 2] = rng.random((T, J), dtype=np.float32)
    k[rng.random((T, J)) < 0.05, :2] = np.nan
    k[np.isnan(k[..., 0]), 2] = 0.0
    k[7] = np.nan  # a frame with nothing
    k[7, :, 2] = 0.0
    fi = np.arange(T, dtype=np.int64) * 3 + 2  # gaps, not starting at 0
    k3 = rng.normal(0, 300, (T, J, 3)).astype(np.float32) if with_3d else None
    box = rng.uniform(0, 1000, (T, 4)).astype(np.float32)
    return KeypointSet(k, fi, "goliath308", keypoints_3d=k3, bbox=box)


def _write(path, kp, form):
    if form == "packed2":
        write_keypoints(path, kp, packed=2)
    elif form == "plain":  # the way a user writes it
        arrays = dict(
            keypoints=kp.keypoints, frame_index=kp.frame_index, layout=np.array(kp.layout), bbox=kp.bbox
        )
        if kp.keypoints_3d is not None:
            arrays["keypoints_3d"] = kp.keypoints_3d
        np.savez(path, **arrays)
    elif form == "compressed":
        write_keypoints(path, kp, compressed=True)
    else:
        write_keypoints(path, kp, packed=True)


@pytest.mark.parametrize("form", ["plain", "compressed", "packed", "packed2"])
def test_selected_frames_equal_the_full_read_selected(tmp_path, form):
    kp = _kp()
    p = tmp_path / "k.npz"
    _write(p, kp, form)
    full = read_keypoints(p)
    assert np.array_equal(full.frame_index, kp.frame_index)
    frames = np.array([2, 5, 23, 24, 26, 1000])  # 24 is not in the file, 1000 neither
    for sel in (dict(frames=frames), dict(stride=5), dict(frames=frames, stride=2)):
        got = read_keypoints(p, **sel)
        keep = np.ones(len(kp), bool)
        if "frames" in sel:
            keep &= np.isin(kp.frame_index, sel["frames"])
        if "stride" in sel:
            keep &= kp.frame_index % sel["stride"] == 0
        want = full.select_frames(keep)
        assert np.array_equal(got.frame_index, kp.frame_index[keep])
        for name in ("keypoints", "keypoints_3d", "bbox"):
            assert np.array_equal(getattr(got, name), getattr(want, name), equal_nan=True), name


@pytest.mark.parametrize("version", [2, 3])
def test_packed_precision_is_within_the_grid_and_boxes_exact(tmp_path, version):
    kp = _kp(T=40, seed=1)
    k = kp.keypoints
    k[3, 0, :2] = (-200.0, 50.0)  # this frame spans > 1024 px: stored exactly
    k[3, 0, 2] = 0.9
    k[5, :, :2] += 70000.0  # far off any image: stored exactly (float32 grid too coarse)
    k3 = kp.keypoints_3d
    k3[:] = np.clip(k3, -450, 450)  # spans < 1024 mm: on the grid …
    k3[9, 4] = (5000.0, 0.0, 0.0)  # … but this frame: stored exactly
    k3[11, 2] = np.nan
    write_keypoints(tmp_path / "p.npz", kp, packed=version)
    got = read_keypoints(tmp_path / "p.npz")
    assert np.array_equal(np.isnan(got.keypoints), np.isnan(k))
    err = np.nanmax(np.abs(got.keypoints[..., :2] - k[..., :2]))
    assert 0.001 < err <= _packing.MAX_ERROR_PX == 1 / 128
    assert np.array_equal(got.keypoints[[3, 5], :, :2], k[[3, 5], :, :2], equal_nan=True)  # the exact frames
    conf_err = np.abs(got.keypoints[..., 2].astype(np.float64) - k[..., 2])
    assert 1e-6 < conf_err.max() <= _packing.MAX_ERROR_CONF * (1 + 1e-3) and _packing.MAX_ERROR_CONF < 1e-5
    assert np.array_equal(got.keypoints[..., 2] == 0, k[..., 2] == 0)  # zero stays exactly zero
    assert np.array_equal(np.isnan(got.keypoints_3d), np.isnan(k3))
    err3 = np.nanmax(np.abs(got.keypoints_3d - k3))
    assert 0.001 < err3 <= 1 / 128
    assert np.array_equal(got.keypoints_3d[9], k3[9])
    assert np.array_equal(got.bbox, kp.bbox)
    with np.load(tmp_path / "p.npz") as z:
        assert sorted(z["xy_exact_rows"].tolist()) == [3, 5] and z["xyz_exact_rows"].tolist() == [9]
        assert int(z[_packing.PACKED_KEY]) == version
        codes = ("xy_q", "xyz_q", "confidence_q") if version == 2 else ("xy_qz", "xyz_qz", "confidence_qz")
        assert [z[c].dtype for c in codes] == ([np.uint16] * 3 if version == 2 else [np.uint8] * 3)
        assert "keypoints_3d" not in z and "confidence" not in z


def test_packed_keeps_confidences_exact_when_some_are_not_in_0_1(tmp_path):
    kp = _kp(T=10, seed=2, with_3d=False)
    kp.keypoints[2, 3, 2] = np.nan  # a finite detection without a confidence (written unchecked)
    write_keypoints(tmp_path / "p.npz", kp, packed=True, check=False)
    got = read_keypoints(tmp_path / "p.npz", check=False)
    assert np.array_equal(got.keypoints[..., 2], kp.keypoints[..., 2], equal_nan=True)
    with np.load(tmp_path / "p.npz") as z:
        assert "confidence_q" not in z and z["confidence"].dtype == np.float32


def test_packed_version_1_files_are_still_read(tmp_path):
    kp = _kp(T=12, seed=3)
    v2 = _packing.pack(kp.keypoints, version=2)
    v1 = {key: v2[key] for key in ("xy_origin", "xy_q", "xy_exact_rows", "xy_exact")}
    v1.update(
        {
            _packing.PACKED_KEY: np.array(1),
            "confidence": kp.keypoints[..., 2],
            "frame_index": kp.frame_index,
            "layout": np.array(kp.layout),
            "keypoints_3d": kp.keypoints_3d,
            "bbox": kp.bbox,
        }
    )
    np.savez(tmp_path / "v1.npz", **v1)
    got = read_keypoints(tmp_path / "v1.npz", frames=kp.frame_index[[1, 4]])
    assert np.array_equal(got.keypoints[..., 2], kp.keypoints[[1, 4], :, 2])
    assert np.array_equal(got.keypoints_3d, kp.keypoints_3d[[1, 4]])
    assert np.nanmax(np.abs(got.keypoints[..., :2] - kp.keypoints[[1, 4], :, :2])) <= 1 / 128


@pytest.mark.parametrize("version", [2, 3])
def test_packed_is_half_of_plain_and_memory_mappable(tmp_path, version):
    kp = _kp(T=200)  # uniform random positions and confidences: nothing for the entropy stage
    kp.keypoints_3d[:] = np.clip(kp.keypoints_3d, -450, 450)
    write_keypoints(tmp_path / "plain.npz", kp, compressed=False)
    write_keypoints(tmp_path / "packed.npz", kp, packed=version)
    ratio = (tmp_path / "packed.npz").stat().st_size / (tmp_path / "plain.npz").stat().st_size
    assert 0.48 < ratio < 0.53  # 6 of 12 bytes per 2D and per 3D keypoint
    with zipfile.ZipFile(tmp_path / "packed.npz") as z:
        deflated = {i.filename[:-4] for i in z.infolist() if i.compress_type != zipfile.ZIP_STORED}
    assert deflated == (set() if version == 2 else {"frame_index", "xy_origin", "xyz_origin"})


def _tracks(T=130, J=308, seed=4) -> KeypointSet:
    """Detections as a detector gives them: smooth tracks plus 2 px noise, random confidences,
    some dropped points, a frame of nothing; 3D tracks with 1 mm noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(T)[:, None]
    centre = np.stack([900 + 200 * np.sin(t / 40.0), 500 + 120 * np.cos(t / 55.0)], -1)  # [T, 1, 2]
    k = np.empty((T, J, 3), np.float32)
    k[..., :2] = centre + rng.uniform(-150, 150, (1, J, 2)) + rng.normal(0, 2.0, (T, J, 2))
    k[..., 2] = 0.7 + 0.28 * rng.random((T, J))
    k[rng.random((T, J)) < 0.03, :2] = np.nan
    k[np.isnan(k[..., 0]), 2] = 0.0
    k[64] = np.nan  # a frame with nothing …
    k[64, :, 2] = 0.0
    k[65, 0, :2] = (-900.0, 40.0)  # … and one stored exactly, next to a chunk boundary (50, 100)
    k3 = rng.uniform(-300, 300, (1, J, 3)) + 30 * np.sin(t / 30.0)[..., None] + rng.normal(0, 1.0, (T, J, 3))
    return KeypointSet(
        k,
        np.arange(T, dtype=np.int64) * 2,
        "goliath308",
        keypoints_3d=k3.astype(np.float32),
        bbox=rng.uniform(0, 1000, (T, 4)).astype(np.float32),
    )


def test_packed_v3_decodes_bit_for_bit_what_v2_decodes_and_is_smaller(tmp_path):
    kp = _tracks()
    write_keypoints(tmp_path / "v2.npz", kp, packed=2)
    write_keypoints(tmp_path / "v3.npz", kp, packed=True)
    for sel in (
        {},
        dict(stride=10),
        dict(frames=[0, 98, 100, 130, 258]),
        dict(frames=[128]),
        dict(frames=[999]),
    ):
        a, b = read_keypoints(tmp_path / "v2.npz", **sel), read_keypoints(tmp_path / "v3.npz", **sel)
        for name in ("frame_index", "keypoints", "keypoints_3d", "bbox"):
            x, y = getattr(a, name), getattr(b, name)
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), (sel, name)
    assert (
        len(read_keypoints(tmp_path / "v3.npz", frames=[128, 130])) == 2
    )  # frames 64, 65: either side of a gap
    size = {v: (tmp_path / f"{v}.npz").stat().st_size for v in ("v2", "v3")}
    # 2 px noise on a 1/64 px grid is ~10.5 bits a coordinate, the confidences ~14.2 bits,
    # 3D with 1 mm noise ~9: ~0.7 of v2
    assert 0.6 < size["v3"] / size["v2"] < 0.8
    with np.load(tmp_path / "v3.npz") as z:
        assert z["chunk_frames"] == 50 and z["xy_qz_ends"].shape == (
            6,
        )  # 130 frames: 3 chunks × 2 byte planes
        assert z["xy_qz_shape"].tolist() == [130, 2, 308] and z["xy_exact_rows"].tolist() == [65]


def test_packed_v3_of_no_frames_and_of_one_frame(tmp_path):
    for T in (0, 1):
        kp = KeypointSet(np.zeros((T, 308, 3), np.float32), np.zeros(T, np.int64), "goliath308")
        kp.keypoints[:, :, :2] = np.linspace(10, 900, 308 * 2, dtype=np.float32).reshape(308, 2)
        write_keypoints(tmp_path / "p.npz", kp, packed=True)
        got = read_keypoints(tmp_path / "p.npz")
        assert got.keypoints.shape == (T, 308, 3)
        if T:
            assert np.nanmax(np.abs(got.keypoints[..., :2] - kp.keypoints[..., :2])) <= 1 / 128


def test_packed_v3_with_a_damaged_chunk_is_an_input_error(tmp_path):
    kp = _tracks(T=70)
    arrays = _packing.pack(kp.keypoints, kp.keypoints_3d)
    blob = arrays["xy_qz"].copy()
    start = int(arrays["xy_qz_ends"][1])  # the second chunk's low bytes
    blob[start + 4 : start + 40] ^= 0x5A
    arrays["xy_qz"] = blob
    np.savez(tmp_path / "bad.npz", frame_index=kp.frame_index, layout=np.array(kp.layout), **arrays)
    assert len(read_keypoints(tmp_path / "bad.npz", frames=[0, 10])) == 2  # the first chunk is intact
    with pytest.raises(InputError, match=r"bad\.npz.*xy_qz, chunk 1"):
        read_keypoints(tmp_path / "bad.npz")
    arrays["xy_qz"], arrays["chunk_frames"] = blob[:-3], np.array(0)  # a cut blob, a broken chunk size
    np.savez(tmp_path / "bad.npz", frame_index=kp.frame_index, layout=np.array(kp.layout), **arrays)
    with pytest.raises(InputError, match=r"bad\.npz.*xy_qz_ends does not fit 70 frames in chunks of 0"):
        read_keypoints(tmp_path / "bad.npz")


def test_packed_v3_with_one_flipped_payload_byte_is_an_input_error(tmp_path):
    """The zstd frames carry checksums: a flipped byte that still decodes is caught, not read as
    other coordinates (the members are memory-mapped, so the zip CRC is not checked)."""
    kp = _tracks(T=70)
    arrays = _packing.pack(kp.keypoints, kp.keypoints_3d)
    caught = 0
    for at in range(20, int(arrays["xy_qz_ends"][0]) - 8, 61):  # positions inside chunk 0's low-byte frame
        blob = arrays["xy_qz"].copy()
        blob[at] ^= 0x01
        np.savez(
            tmp_path / "flip.npz",
            frame_index=kp.frame_index,
            layout=np.array(kp.layout),
            **dict(arrays, xy_qz=blob),
        )
        try:
            got = read_keypoints(tmp_path / "flip.npz")
        except InputError as exc:
            assert "flip.npz" in str(exc) and "xy_qz, chunk 0" in str(exc)
            caught += 1
        else:
            assert np.array_equal(got.keypoints, read_keypoints_of(arrays, kp, tmp_path), equal_nan=True)
    assert caught > 0


def read_keypoints_of(arrays, kp, tmp_path):
    np.savez(tmp_path / "ok.npz", frame_index=kp.frame_index, layout=np.array(kp.layout), **arrays)
    return read_keypoints(tmp_path / "ok.npz").keypoints


def test_only_the_rows_read_are_validated(tmp_path):
    kp = _kp(T=20, with_3d=False)
    k = kp.keypoints
    k[4, 10] = (100.0, 100.0, np.nan)  # invalid: NaN confidence on a finite detection, frame 14
    write_keypoints(tmp_path / "bad.npz", kp, check=False, compressed=False)
    with pytest.raises(InputError, match="NaN confidence"):
        read_keypoints(tmp_path / "bad.npz")
    assert len(read_keypoints(tmp_path / "bad.npz", frames=[2, 5])) == 2


def test_frame_index_is_checked_whole_even_when_rows_are_selected(tmp_path):
    kp = _kp(T=10, with_3d=False)
    fi = kp.frame_index.copy()
    fi[6] = fi[5]  # repeated frame number, not among the frames asked for
    np.savez(tmp_path / "dup.npz", keypoints=kp.keypoints, frame_index=fi, layout=np.array("goliath308"))
    with pytest.raises(InputError, match="not strictly increasing"):
        read_keypoints(tmp_path / "dup.npz", frames=[2])


def test_short_member_and_truncated_file_are_input_errors(tmp_path):
    kp = _kp(T=10, with_3d=False)
    np.savez(
        tmp_path / "short.npz",
        keypoints=kp.keypoints[:5],
        frame_index=kp.frame_index,
        layout=np.array("goliath308"),
    )
    # the words of a full read (validate's): a read of some frames refuses what a full read refuses
    with pytest.raises(
        InputError, match="'frame_index' must be \\(5,\\), one entry per frame; got shape \\(10,\\)"
    ):
        read_keypoints(tmp_path / "short.npz", frames=[2])
    write_keypoints(tmp_path / "ok.npz", kp, compressed=False)
    data = (tmp_path / "ok.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="unreadable keypoint file"):
        read_keypoints(tmp_path / "cut.npz", frames=[2])


def test_save_npz_deflates_only_the_named_members(tmp_path):
    mask = np.zeros((8, 400, 308), bool)
    mask[:, ::7] = True
    x = np.random.default_rng(0).normal(size=(100, 3))
    io.save_npz(tmp_path / "m.npz", compressed=False, deflate=("mask",), mask=mask, x=x)
    with zipfile.ZipFile(tmp_path / "m.npz") as z:
        kinds = {i.filename: i.compress_type for i in z.infolist()}
    assert kinds == {"mask.npy": zipfile.ZIP_DEFLATED, "x.npy": zipfile.ZIP_STORED}
    with np.load(tmp_path / "m.npz") as z:
        assert np.array_equal(z["mask"], mask) and np.array_equal(z["x"], x)
    assert (tmp_path / "m.npz").stat().st_size < mask.nbytes / 10


def test_member_headers_of_every_kind_read_as_numpy_reads_them(tmp_path):
    """The fast path for np.save's standard header and numpy's parser for the rest give the same arrays."""
    from mvbench._npz import NpzMembers

    arrays = dict(
        f4=np.arange(12, dtype="<f4").reshape(3, 4),
        fortran=np.asfortranarray(np.ones((2, 3))),
        text=np.array("goliath308"),
        empty=np.zeros((0, 3), np.int16),
        big_endian=np.array(5, dtype=">i8"),
        scalar=np.float64(2.5),
        raw=np.array([b"ab", b"c"]),
        record=np.zeros(3, dtype=[("x", "<f4")]),
        sub=np.zeros(2, dtype=("<f4", (2,))),
        u1=np.arange(3, dtype=np.uint8),
    )
    p = tmp_path / "x.npz"
    np.savez(p, **arrays)
    with np.load(p) as ref, NpzMembers(p) as z:
        for name in arrays:
            got, want = z.read(name), ref[name]
            assert got.dtype == want.dtype and got.shape == want.shape, name
            assert got.flags.f_contiguous == want.flags.f_contiguous and np.array_equal(got, want), name
