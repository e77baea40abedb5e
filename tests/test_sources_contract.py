"""The model-source contract, for every registered kind: it resolves from a spec, has a ``name``, a
``fingerprint(recording)`` that is stable and changes when the file it reads for that recording
changes, and a ``predict`` that returns a ``KeypointSet`` (or None) with the documented shapes."""

from __future__ import annotations

import dataclasses
import shutil
import textwrap
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

import models_util as tm
from mvbench import KeypointSet, write_keypoints
from mvbench.cohort import Recording, load_cohort
from mvbench.layouts import get_layout
from mvbench.sources import ModelSource, kinds, registry, resolve
from optional import needs

FRAMES = np.array([0, 10, 999])  # 999: past the recording's end, must be absent


@dataclasses.dataclass
class Case:
    """A spec for one kind and how to change the file its source reads for a recording."""

    spec: str
    touch: Callable[[Recording], None]


@pytest.fixture(scope="module")
def cohort_template(tmp_path_factory) -> Path:
    from mvbench.synth import SynthConfig, write_cohort
    from mvbench.synth.video import render_cohort_videos

    path = tmp_path_factory.mktemp("contract") / "cohort"
    write_cohort(
        path,
        SynthConfig(
            subjects=1,
            train_subjects=0,
            frames=20,
            cameras=2,
            recordings_per_session=1,
            image_size=(320, 240),
            seed=3,
        ),
        overwrite=True,
    )
    render_cohort_videos(path)
    return path


@pytest.fixture
def recording(cohort_template, tmp_path) -> Recording:
    shutil.copytree(cohort_template, tmp_path / "cohort")
    return load_cohort(tmp_path / "cohort").recordings[0]


def _shift_keypoints(source: str) -> Callable[[Recording], None]:
    def touch(rec: Recording) -> None:
        for cam in rec.session.cameras:
            kp = rec.load(source, cam)
            k = kp.keypoints.copy()
            k[..., :2] += 1.0
            write_keypoints(rec.keypoint_path(source, cam), dataclasses.replace(kp, keypoints=k))

    return touch


def _keypoints(rec: Recording, tmp: Path) -> Case:
    return Case("keypoints:sapiens", _shift_keypoints("sapiens"))


def _trc(rec: Recording, tmp: Path) -> Case:
    from mvbench.interop.trc import MarkerData, write_trc
    from mvbench.synth import load_ground_truth

    names = list(get_layout("coco17").keypoints)
    gt = load_ground_truth(rec.ground_truth_path)["keypoints_3d"]  # world mm, goliath308
    goliath = get_layout("goliath308").lookup
    world = gt[:, [goliath[n] for n in names]]

    def write(offset_mm: float) -> None:
        write_trc(
            rec.path / "pose-3d" / "x.trc",
            MarkerData(world + offset_mm, names, np.arange(len(world)), rec.session.fps, "mm"),
        )

    (rec.path / "pose-3d").mkdir()
    write(0.0)
    return Case("trc:pose-3d/*.trc:layout=coco17", lambda r: write(1.0))


_MODULE = textwrap.dedent('''
    from mvbench.sources import KeypointsSource

    class Scaled:
        """A stored source scaled about the image origin."""
        def __init__(self, source, scale):
            self.inner, self.scale, self.name = KeypointsSource(source), scale, f"scaled-{source}"
        def predict(self, recording, camera, frame_index):
            kp = self.inner.predict(recording, camera, frame_index)
            if kp is None:
                return None
            k = kp.keypoints.copy()
            k[..., :2] *= self.scale
            return type(kp)(k, kp.frame_index, kp.layout)
        def fingerprint(self, recording):
            return f"{self.scale}|{self.inner.fingerprint(recording)}"

    def make(source="sapiens", scale=1.0):
        return Scaled(source, scale)
''')


def _module(rec: Recording, tmp: Path) -> Case:
    path = tmp / "contract_models.py"
    path.write_text(_MODULE)
    return Case(f"module:{path}:make:source=sapiens:scale=0.5", _shift_keypoints("sapiens"))


def _onnx(rec: Recording, tmp: Path) -> Case:
    path = tm.peak_model(tmp / "m.onnx", 17, (192, 256), "heatmap")
    return Case(f"onnx:{path}:layout=coco17:batch=2", _shift_keypoints("sapiens"))  # its boxes: sapiens


def _torch(rec: Recording, tmp: Path) -> Case:
    import warnings

    torch = pytest.importorskip(
        "torch"
    )  # the case is marked needs("torch"); this keeps collection clean without it

    class Peaks(torch.nn.Module):  # 17 heatmaps at stride 4: the mean colour, pooled
        def forward(self, x):
            return torch.nn.functional.avg_pool2d(x.mean(1, keepdim=True), 4).repeat(1, 17, 1, 1)

    with warnings.catch_warnings():  # torch marks TorchScript deprecated; labs still ship it
        warnings.simplefilter("ignore")
        traced = torch.jit.trace(Peaks().eval(), torch.zeros(1, 3, 256, 192))
    traced.save(str(tmp / "m.pt"))
    return Case(f"torch:{tmp / 'm.pt'}:layout=coco17:input=192x256:batch=2", _shift_keypoints("sapiens"))


def _distill_config(rec: Recording, tmp: Path) -> Path:
    from distill.config import dump_config
    from distill.demo import demo_config

    cfg = demo_config(
        rec.session.cohort_root,
        data={"crop_hw": [32, 24], "mesh_spacing_mm": 30.0},
        features={"token_dim": 32, "hidden": 32},
    )
    path = tmp / "train.toml"
    path.write_text(dump_config(cfg.absolute()))
    return path


def _touch_ground_truth(rec: Recording) -> None:
    path = Path(rec.ground_truth_path)
    with np.load(path) as z:
        arrays = dict(z)
    np.savez(path, **arrays, touched=np.ones(1))


def _base(rec: Recording, tmp: Path) -> Case:
    return Case(f"base:config={_distill_config(rec, tmp)}", _touch_ground_truth)


def _checkpoint(rec: Recording, tmp: Path) -> Case:
    from distill import checkpoint, components
    from distill.config import dump_config, load_config

    cfg = load_config(_distill_config(rec, tmp))
    head = components.base_head_for(cfg)
    spec = checkpoint.CheckpointSpec(
        config_text=dump_config(cfg),
        layout_json=components.student_body(cfg).layout.to_json(),
        token_dim=cfg.features.token_dim,
        hidden=int(head.hidden),
    )
    checkpoint.save_run_checkpoint(tmp / "run", head=head, opt_state=None, step=0, spec=spec)
    return Case(f"checkpoint:{tmp / 'run'}", _touch_ground_truth)


CASES: dict[str, Callable[[Recording, Path], Case]] = {
    "keypoints": _keypoints,
    "trc": _trc,
    "module": _module,
    "onnx": _onnx,
    "torch": _torch,
    "base": _base,
    "checkpoint": _checkpoint,
}
MARKS = {"torch": needs("torch")}


def _own_kinds() -> list[str]:
    """The kinds of this distribution (a plug-in installed beside it brings its own tests)."""
    eps = registry.registered_models()
    return [k for k in kinds() if k not in eps or (eps[k].dist is not None and eps[k].dist.name == "mvbench")]


def test_every_registered_kind_has_a_contract_case():
    assert set(_own_kinds()) <= set(CASES), "add a case for the new kind to CASES"


def _check_output(kp: KeypointSet | None, frame_index: np.ndarray) -> None:
    assert isinstance(kp, KeypointSet), type(kp)
    n_frames, n_joints = len(kp.frame_index), len(get_layout(kp.layout))
    assert n_frames > 0 and set(kp.frame_index.tolist()) <= set(frame_index.tolist())
    assert kp.keypoints.shape == (n_frames, n_joints, 3)
    conf = kp.keypoints[..., 2]
    assert np.all((conf[np.isfinite(conf)] >= 0) & (conf[np.isfinite(conf)] <= 1))
    if kp.keypoints_3d is not None:
        assert kp.keypoints_3d.shape == (n_frames, n_joints, 3)


@pytest.mark.parametrize("kind", [pytest.param(k, marks=MARKS.get(k, ())) for k in CASES])
def test_source_contract(kind, recording, tmp_path):
    case = CASES[kind](recording, tmp_path)
    source = resolve(case.spec)
    assert isinstance(source, ModelSource)  # name, predict and fingerprint
    assert isinstance(source.name, str) and source.name
    camera = recording.session.cameras[0]
    _check_output(source.predict(recording, camera, FRAMES), FRAMES)
    before = source.fingerprint(recording)
    assert isinstance(before, str)
    assert source.fingerprint(recording) == before == resolve(case.spec).fingerprint(recording)
    case.touch(recording)
    assert source.fingerprint(recording) != before
    assert resolve(f"lbl={case.spec}").name == "lbl"
