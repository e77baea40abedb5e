"""The trainer config: defaults are the paper's, every key round-trips, bad keys are named."""

from __future__ import annotations

import pytest

from distill.config import Config, config_from_text, dump_config, load_config
from mvbench.errors import InputError


def _write(tmp_path, text):
    p = tmp_path / "train.toml"
    p.write_text(text)
    return p


def test_defaults_are_the_published_values():
    c = Config()
    assert (c.loss.w_kpt, c.loss.w_normal, c.loss.w_depth, c.loss.w_silh, c.loss.lambda_ss) == (
        0.5,
        0.5,
        0.5,
        0.1,
        0.0,
    )
    assert (c.loss.kpt_w_major12, c.loss.kpt_w_head5, c.loss.kpt_w_face, c.loss.conf_gate) == (
        1.0,
        1.0,
        0.1,
        0.3,
    )
    assert (c.gate.min_score, c.gate.min_mask_px, c.gate.min_iou, c.gate.min_inside) == (0.5, 5000, 0.35, 0.7)
    assert (c.optim.lr, c.optim.clip_norm, c.optim.steps, c.loader.stride) == (2e-5, 1.0, 20000, 10)
    assert c.train.train_shape_scale is False


def test_file_round_trip_and_relative_paths(tmp_path):
    p = _write(
        tmp_path,
        '[data]\ncohort = "cohort"\n[optim]\nlr = 1e-3\nsteps = 50\nwarmup_steps = 5\n'
        "[loss]\nface_neck_classes = [2]\nhair_classes = [3]\n",
    )
    c = load_config(p)
    assert c.optim.lr == 1e-3 and c.optim.steps == 50 and c.loss.face_neck_classes == (2,)
    assert c.resolve(c.data.cohort) == tmp_path / "cohort"
    assert config_from_text(dump_config(c)).to_dict() == c.to_dict()
    assert c.absolute().data.cohort == str((tmp_path / "cohort").resolve())


def test_the_loss_section_is_the_losses_own_type():
    """One LossConfig: what the file names is what the losses get (nothing converted or dropped),
    hashable for the jitted step, and checked when built in code too."""
    import pydantic

    from distill import losses

    c = Config().replace(loss={"w_depth": 0.25, "face_neck_classes": [2], "hair_classes": [3]})
    assert type(c.loss) is losses.LossConfig
    assert c.loss.w_depth == 0.25 and c.loss.exclude_classes == (2, 3)
    assert losses.loss_weights(c.loss)["depth"] == 0.25
    assert hash(c.loss) == hash(
        Config().replace(loss={"w_depth": 0.25, "face_neck_classes": [2], "hair_classes": [3]}).loss
    )
    assert c.loss != Config().loss
    with pytest.raises(pydantic.ValidationError, match="kpt_robust"):
        losses.LossConfig(kpt_robust="l2")


@pytest.mark.parametrize(
    "text, needle",
    [
        ("[optim]\nlrr = 1.0\n", "optim.lrr"),
        ("[optimiser]\nlr = 1.0\n", "[optimiser]"),
        ("[optim]\nlr = -1.0\n", "optim.lr"),
        ("[optim]\nsteps = 2.5\n", "optim.steps"),
        ("[optim]\nbatch_size = true\n", "optim.batch_size"),
        ("[train]\ntrain_shape_scale = 1\n", "train.train_shape_scale"),
        ("[gate]\nmin_iou = 1.5\n", "gate.min_iou"),
        ("[data]\ncrop_hw = [64]\n", "data.crop_hw"),
        ('[data]\nteacher = "sapiens"\n', "data.teacher"),
        ('[loss]\nkpt_robust = "l2"\n', "loss.kpt_robust"),
        ("[loss]\nnormal_transform = [[1, 0], [0, 1], [0, 0]]\n", "loss.normal_transform"),
        ('[loss]\nhair_classes = ["hair"]\n', "loss.hair_classes"),
        ("[optim]\nsteps = 10\nwarmup_steps = 20\n", "warmup_steps"),
        ("optim = 3\n", "[optim]"),
        ("[optim\n", "invalid TOML"),
        ('[optim]\nlr = "1e-3"\n', "optim.lr"),
        ("[optim]\nlr = nan\n", "optim.lr"),
        ("[optim]\nclip_norm = 0\n", "optim.clip_norm"),
        ("[data]\ncrop_hw = [64, 48, 2]\n", "data.crop_hw"),
        ("[data]\ncrop_hw = [64, 4]\n", "data.crop_hw"),
        ("[loss]\nhair_classes = [-1]\n", "loss.hair_classes"),
        ('[loss]\nlens = "yes"\n', "loss.lens"),
        ("[teacher]\ndepth_scale_range = [2.0, 1.0]\n", "teacher.depth_scale_range"),
        ('[model]\nbody = "mhr:asset.npz"\n', "model.head"),
        ('[model]\nbody = "smpl"\n', "model.body"),
        ('[model]\ncamera_centre = "imgae"\n', "model.camera_centre"),
        ('[model]\ncamera_centre = "image"\n', "model.camera_centre"),  # the fitted head has no camera
        ('base_dir = "/tmp"\n', "[base_dir]"),
    ],
)
def test_bad_keys_are_rejected_by_name(tmp_path, text, needle):
    p = _write(tmp_path, text)
    with pytest.raises(InputError) as err:
        load_config(p)
    assert needle in str(err.value) and str(p) in str(err.value)
    assert "\n" not in str(err.value)  # one line


def test_camera_centre_key(tmp_path):
    """``[model] camera_centre``: ``auto`` by default (the SAM 3D Body checkpoint's model_config.yaml
    decides); ``intrinsics`` / ``image`` with SAM 3D Body's head round-trip; anything else, or a
    centre for the fitted head, is one line naming the key and the values it takes."""
    assert Config().model.camera_centre == "auto"
    sam = '[model]\nbody = "mhr:a.npz"\nhead = "sam3dbody:c.safetensors"\n[data]\nfeatures = "cached:tok"\n'
    for centre in ("auto", "intrinsics", "image"):
        c = load_config(_write(tmp_path, sam.replace("[data]", f'camera_centre = "{centre}"\n[data]')))
        assert c.model.camera_centre == centre
        assert config_from_text(dump_config(c)).model.camera_centre == centre
    p = _write(tmp_path, sam.replace("[data]", 'camera_centre = "principal"\n[data]'))
    with pytest.raises(InputError) as err:
        load_config(p)
    assert (
        str(err.value) == f"{p}: model.camera_centre must be 'auto', 'intrinsics' or 'image', got 'principal'"
    )
    p = _write(tmp_path, '[model]\ncamera_centre = "intrinsics"\n')
    with pytest.raises(InputError, match="fitted head has no camera"):
        load_config(p)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_config(tmp_path / "nope.toml")


def test_cli_rejects_a_bad_config_with_exit_code_2(tmp_path, capsys):
    from mvbench.cli import main

    p = _write(tmp_path, "[optim]\nlrr = 1.0\n")
    assert main(["distill", "train", str(p), "--no-progress"]) == 2
    assert "optim.lrr" in capsys.readouterr().err


def test_removed_keys_are_dropped_from_checkpoint_configs_only(tmp_path):
    """An older checkpoint's stored config (photometric_jitter, kpt_w_body) still reads; a user's
    config file with those keys is told they are unknown."""
    text = (
        dump_config(Config())
        .replace("[loader]\n", "[loader]\nphotometric_jitter = 0.1\n", 1)
        .replace("[loss]\n", "[loss]\nkpt_w_body = 0.5\n", 1)
    )
    assert "photometric_jitter" in text and "kpt_w_body" in text
    assert config_from_text(text).to_dict() == Config().to_dict()
    with pytest.raises(InputError, match="photometric_jitter"):
        load_config(_write(tmp_path, text))


def test_the_example_config_is_the_demo_run_every_key_written():
    """examples/distill_train.toml loads, states every section and key, and is exactly the demo's
    training run (so the example cannot drift from what `mvbench demo` trains)."""
    from pathlib import Path

    from distill.config_sections import SECTIONS
    from distill.demo import demo_config
    from mvbench.io import read_toml

    path = Path(__file__).resolve().parent.parent / "examples" / "distill_train.toml"
    cfg = load_config(path)
    assert cfg.resolve(cfg.data.cohort) == path.parent / "../mvbench-demo/cohort"
    expected = demo_config(cfg.data.cohort).to_dict()
    assert cfg.to_dict() == expected
    written = read_toml(path, "config file")
    assert list(written) == list(SECTIONS)
    for name, section in SECTIONS.items():
        assert set(written[name]) == set(section.__pydantic_fields__), name
