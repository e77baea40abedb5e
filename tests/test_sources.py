"""Model sources: spec parsing and resolution (keypoints, module, entry points, checkpoint paths)."""

from __future__ import annotations

import importlib.metadata as md
import textwrap

import numpy as np
import pytest

from mvbench import KeypointSet, write_keypoints
from mvbench.cohort import Recording, Session
from mvbench.errors import InputError
from mvbench.sources import (
    KeypointsSource,
    ModelSpec,
    base,
    parse_model_arg,
    parse_module_spec,
    registry,
    resolve,
)


def _recording(tmp_path):
    session = Session(
        "s01", "sess1", tmp_path / "s01" / "sess1", None, 30.0, ["cam01", "cam02"], "calibration.toml"
    )
    rec = Recording("rec1", session.path / "rec1", session)
    session.recordings = [rec]
    return rec


def _kp(frames, layout="coco17", value=1.0):
    T = len(frames)
    k = np.full((T, 17, 3), value, dtype=np.float32)
    k[..., 0] += np.asarray(frames, dtype=np.float32)[:, None]  # x encodes the frame number
    return KeypointSet(k, np.asarray(frames, dtype=np.int64), layout)


def test_parse_model_arg_labels_and_bare_specs():
    assert parse_model_arg("base=keypoints:sam3d-sim") == ModelSpec("base", "keypoints:sam3d-sim")
    assert parse_model_arg("keypoints:sapiens") == ModelSpec(None, "keypoints:sapiens")
    # options of a module spec are not a label
    assert parse_model_arg("module:pkg.mod:make:noise=3") == ModelSpec(None, "module:pkg.mod:make:noise=3")
    assert parse_model_arg("mine=module:pkg.mod:make:noise=3") == ModelSpec(
        "mine", "module:pkg.mod:make:noise=3"
    )


def test_parse_module_spec_options_are_literals():
    assert parse_module_spec("module:pkg.mod:make") == ("pkg.mod", "make", {})
    mod, fn, opts = parse_module_spec("module:/x/y.py:make:noise_mm=2.5,seed=3,tag=abc,flag=True")
    assert (mod, fn) == ("/x/y.py", "make")
    assert opts == {"noise_mm": 2.5, "seed": 3, "tag": "abc", "flag": True}
    with pytest.raises(InputError, match="module:pkg.mod:factory"):
        parse_module_spec("module:onlyone")


def test_relative_module_file_made_absolute(tmp_path, monkeypatch):
    from mvbench.sources.module import absolute_module_spec

    monkeypatch.chdir(tmp_path)
    assert absolute_module_spec("module:m/x.py:make:a=1") == f"module:{tmp_path}/m/x.py:make:a=1"
    assert absolute_module_spec("module:pkg.mod:make") == "module:pkg.mod:make"


def test_keypoints_source_selects_requested_frames(tmp_path):
    rec = _recording(tmp_path)
    write_keypoints(rec.keypoint_path("m", "cam01"), _kp(np.arange(0, 30)))
    src = resolve("keypoints:m")
    assert src.name == "m"
    got = src.predict(rec, "cam01", np.array([0, 10, 20, 40]))
    assert got.frame_index.tolist() == [0, 10, 20]
    assert got.keypoints[:, 0, 0].tolist() == [1.0, 11.0, 21.0]
    assert src.predict(rec, "cam02", np.array([0])) is None  # no file → no output for this camera
    rec.keypoint_path("m", "cam02").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="cam02.npz"):
        src.predict(rec, "cam02", np.array([0]))


def test_keypoints_fingerprint_follows_files(tmp_path):
    rec = _recording(tmp_path)
    src = KeypointsSource("m")
    write_keypoints(rec.keypoint_path("m", "cam01"), _kp([0, 10]))
    a = src.fingerprint(rec)
    assert src.fingerprint(rec) == a
    write_keypoints(rec.keypoint_path("m", "cam01"), _kp([0, 10, 20]))
    assert src.fingerprint(rec) != a


def test_label_applies_to_any_source(tmp_path):
    rec = _recording(tmp_path)
    write_keypoints(rec.keypoint_path("m", "cam01"), _kp([0, 10]))
    src = resolve("teacher=keypoints:m")
    assert src.name == "teacher"
    assert src.predict(rec, "cam01", np.array([10])).frame_index.tolist() == [10]
    assert src.fingerprint(rec) == KeypointsSource("m").fingerprint(rec)


_MODULE = textwrap.dedent("""
    class Offset:
        def __init__(self, dx, name):
            self.dx, self.name = dx, name
        def predict(self, recording, camera, frame_index):
            return None
    def make(dx=0.0, name="offset"):
        return Offset(dx, name)
    def not_a_source():
        return 42
""")


def test_module_source_from_file_and_package(tmp_path, monkeypatch):
    path = tmp_path / "mymodels.py"
    path.write_text(_MODULE)
    src = resolve(f"module:{path}:make:dx=3,name=shifted")
    assert (src.dx, src.name) == (3, "shifted")
    monkeypatch.syspath_prepend(str(tmp_path))
    src = resolve("lbl=module:mymodels:make")
    assert src.name == "lbl" and src.dx == 0.0
    with pytest.raises(InputError, match="no callable 'nope'"):
        resolve("module:mymodels:nope")
    with pytest.raises(InputError, match="cannot import"):
        resolve("module:no_such_pkg_xyz.mod:make")
    with pytest.raises(InputError, match="without predict"):
        resolve("module:mymodels:not_a_source")


def test_entry_points_and_checkpoint_paths(tmp_path, monkeypatch):
    (tmp_path / "epmodels.py").write_text(
        _MODULE
        + textwrap.dedent("""
        def checkpoint(path):
            return Offset(0.0, "ckpt:" + str(path))
    """)
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    eps = {
        "shifter": md.EntryPoint("shifter", "epmodels:make", base.ENTRY_POINT_GROUP),
        "checkpoint": md.EntryPoint("checkpoint", "epmodels:checkpoint", base.ENTRY_POINT_GROUP),
    }
    monkeypatch.setattr(registry, "registered_models", lambda: eps)
    assert resolve("shifter").name == "offset"
    ckpt = tmp_path / "run1" / "final.eqx"
    ckpt.parent.mkdir()
    ckpt.write_bytes(b"weights")
    assert resolve(str(ckpt)).name == f"ckpt:{ckpt}"
    assert resolve(f"ours={ckpt}").name == "ours"
    with pytest.raises(InputError) as exc:
        resolve("no-such-model")
    assert "keypoints:SOURCE" in exc.value.problem and "shifter" in exc.value.problem


def test_checkpoint_path_without_registered_checkpoint(tmp_path, monkeypatch):
    monkeypatch.setattr(registry, "registered_models", lambda: {})
    p = tmp_path / "model.ckpt"
    p.write_bytes(b"")
    with pytest.raises(InputError, match="no 'checkpoint' model source"):
        resolve(str(p))


def test_frame_model_decodes_only_sampled_frames(tmp_path):
    import cv2

    from mvbench.sources import FrameModel

    rec = _recording(tmp_path)
    path = rec.video_path("cam01")
    path.parent.mkdir(parents=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30, (96, 48))
    for i in range(35):  # a bright disc whose x position encodes the frame number
        img = np.zeros((48, 96, 3), np.uint8)
        cv2.circle(img, (10 + 2 * i, 24), 3, (255, 255, 255), -1)
        writer.write(img)
    writer.release()
    seen = []

    def detect(images, frame_index):
        seen.append(frame_index.tolist())
        gray = images.mean(-1)
        x = np.array([np.average(np.arange(96), weights=g.sum(0)) for g in gray])
        k = np.zeros((len(x), 17, 3), np.float32)
        k[:, 0] = np.stack([x, np.full_like(x, 24.0), np.ones_like(x)], -1)
        return KeypointSet(k, frame_index, "coco17")

    model = FrameModel("disc", detect)
    got = model.predict(rec, "cam01", np.array([0, 10, 20, 30, 40]))
    assert seen == [[0, 10, 20, 30]]  # only the sampled frames, those past the end absent
    np.testing.assert_allclose(got.keypoints[:, 0, 0], [10, 30, 50, 70], atol=0.5)
    assert model.predict(rec, "cam02", np.array([0])) is None  # no video for this camera


def test_one_grammar_for_every_kind():
    from mvbench.sources import Spec, parse_spec

    assert parse_spec("trc:C:\\p2s\\x.trc:up=y") == Spec(
        "trc", "C:\\p2s\\x.trc", {"up": "y"}
    )  # drive letter kept
    assert parse_spec("onnx:/m/a:b.onnx:rgb:layout=coco17:mean=0,0,0", ("rgb", "bgr")) == Spec(
        "onnx", "/m/a:b.onnx", {"rgb": True, "layout": "coco17", "mean": "0,0,0"}
    )
    assert parse_spec("base") == Spec("base")
    assert parse_spec("base:config=t.toml") == Spec("base", "", {"config": "t.toml"})
    assert (
        parse_spec("trc:/data/run=3/x.trc").target == "/data/run=3/x.trc"
    )  # not key=value: part of the target
    for text in (
        "onnx:m.onnx:bgr:batch=2",
        "module:pkg.mod:make:a=1",
        "base:config=t.toml",
        "keypoints:sapiens",
    ):
        assert str(parse_spec(text, ("rgb", "bgr"))) == text
    with pytest.raises(
        InputError,
        match=r"^model spec 'onnx:m.onnx:layout=x:oops': option 'oops' is not "
        r"key=value \(or the flag rgb/bgr\)$",
    ):
        parse_spec("onnx:m.onnx:layout=x:oops", ("rgb", "bgr"))


def test_module_options_colon_and_comma_forms_agree():
    colon = parse_module_spec("module:pkg.mod:make:noise_mm=2.5:tag=abc:xs=[1, 2]")
    comma = parse_module_spec("module:pkg.mod:make:noise_mm=2.5,tag=abc,xs=[1, 2]")
    assert colon == comma == ("pkg.mod", "make", {"noise_mm": 2.5, "tag": "abc", "xs": [1, 2]})
    assert parse_module_spec("module:C:\\lab\\m.py:make")[:2] == ("C:\\lab\\m.py", "make")


@pytest.mark.parametrize(
    "spec, message",
    [
        ("keypoints:m:x=1", "model spec 'keypoints:m:x=1': keypoints:SOURCE takes no options"),
        (
            "trc:x.trc:colour=red",
            "model spec 'trc:x.trc:colour=red': unknown option 'colour'; known: up, layout, units",
        ),
        ("trc:x.trc:up=x", "model spec 'trc:x.trc:up=x': up must be y or z"),
        ("trc::up=y", "model spec 'trc::up=y' must be trc:PATTERN"),
        (
            "module:pkg.mod:make:a=1:oops",
            "model spec 'module:pkg.mod:make:a=1:oops': option 'oops' is not key=value",
        ),
    ],
)
def test_bad_specs_are_one_line_errors_naming_the_spec(spec, message):
    with pytest.raises(InputError) as exc:
        resolve(spec)
    assert message in exc.value.problem and "\n" not in exc.value.problem


def test_entry_points_take_a_target_and_options(tmp_path, monkeypatch):
    (tmp_path / "epopts.py").write_text(
        _MODULE
        + textwrap.dedent("""
        def checkpoint(path, name="ckpt"):
            return Offset(0.0, name + ":" + str(path))
    """)
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    eps = {
        "shifter": md.EntryPoint("shifter", "epopts:make", base.ENTRY_POINT_GROUP),
        "checkpoint": md.EntryPoint("checkpoint", "epopts:checkpoint", base.ENTRY_POINT_GROUP),
    }
    monkeypatch.setattr(registry, "registered_models", lambda: eps)
    src = resolve("shifter:dx=2:name=two")
    assert (src.name, src.dx) == ("two", "2")  # entry-point options are strings
    assert resolve("checkpoint:/runs/a:name=mine").name == "mine:/runs/a"
    with pytest.raises(InputError, match=r"model spec 'shifter:nope=1': shifter\(nope=\) failed \(TypeError"):
        resolve("shifter:nope=1")


def test_register_source_adds_a_kind(monkeypatch):
    from mvbench.sources import register_source

    monkeypatch.setattr(registry, "SOURCES", dict(registry.SOURCES))

    @register_source("fixed", form="fixed:NAME[:dx=MM]")
    def fixed(spec):
        return KeypointsSource(spec.target)

    assert "fixed" in registry.kinds() and "fixed:NAME[:dx=MM]" in registry.known_specs()
    assert resolve("fixed:sapiens").source == "sapiens"
