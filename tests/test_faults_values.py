"""Values a command must refuse before any work (issue 32): option values that make no sense (a σ of
0 mm fails every point silently, a confidence gate of 1.5, a smoothing cutoff above the Nyquist
frequency, a 0-frame board video, a 0×5 crop, a negative λ), `report` inputs that are not finite
numbers (named by file and line), and an empty teacher cache (which pointed at `[gate]`).

Each exits 2 with one line and changes nothing (hashed).
"""

from __future__ import annotations

import pytest

from faults_util import cli, copy_tree, error_lines, evaluate_args, hashes, write_tiny_cohort


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    root = tmp_path_factory.mktemp("values")
    cohort = write_tiny_cohort(root / "cohort")
    assert cli(*evaluate_args(cohort, root / "results"))[0] == 0
    return root, cohort


REC = "infant01/s1/rec01"

OPTIONS = {
    "sigma_mm_0": (["triangulate", REC, "--sigma-mm", "0"], "--sigma-mm must be > 0 mm, got 0"),
    "sigma_mm_negative": (["triangulate", REC, "--sigma-mm", "-5"], "--sigma-mm must be > 0 mm, got -5"),
    "conf_gate_above_1": (
        ["triangulate", REC, "--conf-gate", "1.5"],
        "--conf-gate must be a confidence in [0, 1], got 1.5",
    ),
    "conf_gate_negative": (
        ["triangulate", REC, "--conf-gate", "-1"],
        "--conf-gate must be a confidence in [0, 1], got -1",
    ),
    "sigma_px_negative": (["triangulate", REC, "--refine", "--sigma-px", "-1"], "--sigma-px must be > 0 px"),
    "max_gap_negative": (
        ["triangulate", REC, "--temporal", "5", "--max-gap-s", "-1"],
        "--max-gap-s must be ≥ 0 s",
    ),
    "temporal_above_nyquist": (
        ["triangulate", REC, "--temporal", "1000"],
        "--temporal 1000 Hz must be below half the frame rate (30 fps in ",
    ),
    "overlay_conf_gate": (
        ["overlay", REC, "--frames", "0", "--out", "OUT", "--conf-gate", "2"],
        "--conf-gate must be a confidence in [0, 1], got 2",
    ),
    "teach_crop": (
        [
            "distill",
            "teach",
            "COHORT",
            "--pose",
            "onnx:p.onnx",
            "--depth",
            "onnx:d.onnx",
            "--normals",
            "onnx:n.onnx",
            "--seg",
            "onnx:s.onnx",
            "--out",
            "OUT",
            "--crop",
            "0x5",
        ],
        "--crop must be at least 8x8 px, got '0x5'",
    ),
    "teach_mask_class": (
        [
            "distill",
            "teach",
            "COHORT",
            "--pose",
            "onnx:p.onnx",
            "--depth",
            "onnx:d.onnx",
            "--normals",
            "onnx:n.onnx",
            "--seg",
            "onnx:s.onnx",
            "--out",
            "OUT",
            "--mask-exclude",
            "-2",
        ],
        "--mask-exclude holds class ids ≥ 0, got '-2'",
    ),
}


@pytest.mark.parametrize("case", sorted(OPTIONS))
def test_option_values_refused(base, tmp_path, case):
    root, cohort = base
    cohort = copy_tree(cohort, tmp_path / "cohort")
    args, want = OPTIONS[case]
    args = [
        str(cohort / a)
        if a == REC
        else str(cohort)
        if a == "COHORT"
        else str(tmp_path / "out")
        if a == "OUT"
        else a
        for a in args
    ]
    before = hashes(tmp_path)
    code, err = cli(*args)
    assert code == 2, err
    (line,) = error_lines(err)
    assert line.startswith(f"mvbench: error: {want}"), line
    assert hashes(tmp_path) == before and not (tmp_path / "out").exists()


def test_synth_board_frames_below_2(tmp_path):
    """A 0-frame board video was an internal error (scipy's spline) after the cohort was written."""
    code, err = cli(
        "synth",
        tmp_path / "c",
        "--subjects",
        "1",
        "--train-subjects",
        "0",
        "--frames",
        "5",
        "--cameras",
        "2",
        "--board-frames",
        "0",
    )
    assert code == 2 and "internal error" not in err
    assert "Invalid value for '--board-frames'" in err and not (tmp_path / "c").exists()


def test_temporal_gaps_are_not_counted_as_negative_failures(base, tmp_path):
    """With --temporal, filled gaps have < 2 cameras and a point: the failure line said "-227 degenerate"."""
    from faults_util import cli_output

    root, cohort = base
    cohort = copy_tree(cohort, tmp_path / "cohort")
    code, out, err = cli_output("triangulate", cohort / REC, "--temporal", "5")
    assert code == 0, err
    counts = out.split(" failed (")[1].split(")")[0]  # "N with < 2 usable cameras, M degenerate"
    too_few, degenerate = (int(part.split()[0].replace(",", "")) for part in counts.split(", "))
    assert too_few >= 0 and degenerate >= 0


def _edit_line(path, line_no, column, value):
    lines = path.read_text().splitlines()
    head = lines[0].split(",")
    cells = lines[line_no - 1].split(",")
    cells[head.index(column)] = value
    lines[line_no - 1] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("value", ["inf", "-inf"])
def test_report_refuses_an_infinite_value_naming_file_and_line(base, tmp_path, value):
    """Silent wrong: `report` took inf and printed numpy's RuntimeWarning."""
    root, _ = base
    results = copy_tree(root / "results", tmp_path / "results")
    per_infant = results / "per_infant.csv"
    _edit_line(per_infant, 4, "value", value)
    before = hashes(tmp_path)
    code, err = cli("report", results, "--baseline", "sapiens", "--out", tmp_path / "report")
    assert code == 2 and "RuntimeWarning" not in err
    assert error_lines(err) == [
        f"mvbench: error: {per_infant}: line 4: value = {value} is not a finite number (write "
        f"NaN or leave the cell empty for a missing value)"
    ]
    assert hashes(tmp_path) == before and not (tmp_path / "report").exists()


def test_report_refuses_infinite_published_values_and_losses(base, tmp_path):
    root, _ = base
    published = tmp_path / "published.csv"
    published.write_text("model,metric,value,spread\nsapiens,reproj_px,4.2,0.3\nsapiens,gc5,0.5,inf\n")
    code, err = cli(
        "report",
        root / "results",
        "--baseline",
        "sapiens",
        "--out",
        tmp_path / "r1",
        "--published",
        published,
    )
    assert code == 2 and error_lines(err) == [
        f"mvbench: error: {published}: line 3: spread = inf is not a finite "
        f"number (write NaN or leave the cell empty for a missing value)"
    ]
    toml = tmp_path / "published.toml"
    toml.write_text('[[published]]\nmodel = "sapiens"\nmetric = "gc5"\nvalue = inf\n')
    code, err = cli(
        "report", root / "results", "--baseline", "sapiens", "--out", tmp_path / "r2", "--published", toml
    )
    assert code == 2 and "[[published]] entry 1: value = inf is not a finite number" in err
    log = tmp_path / "log.jsonl"
    log.write_text(
        '{"step": 1, "split": "val", "term": "kpt", "value": 1.0, "weight": 0.5}\n\n'
        '{"step": 1, "split": "val", "term": "total", "value": Infinity, "weight": 1.0}\n'
    )
    code, err = cli(
        "report", root / "results", "--baseline", "sapiens", "--out", tmp_path / "r3", "--train-log", log
    )
    assert code == 2 and error_lines(err) == [
        f"mvbench: error: {log}: line 3: value = inf is not a finite number "
        f"(write NaN or leave the cell empty for a missing value)"
    ]
    assert not any((tmp_path / r).exists() for r in ("r1", "r2", "r3"))


def test_an_empty_teacher_cache_is_named_not_the_gate(base, tmp_path):
    """Misleading: an empty teacher cache ended in "the loader rejected N frames in a row …; check the
    gate thresholds in [gate]"."""
    _, cohort = base
    cache = tmp_path / "cache"
    cache.mkdir()
    cfg = tmp_path / "train.toml"
    cfg.write_text(
        f'[data]\ncohort = "{cohort}"\nteacher = "cached:{cache}"\ncrop_hw = [32, 24]\n'
        "[optim]\nsteps = 1\nwarmup_steps = 1\n"
    )
    code, err = cli("distill", "train", cfg, "--out", tmp_path / "run", "--no-progress")
    assert code == 2
    assert error_lines(err) == [
        f"mvbench: error: {cache}: teacher label directory holds no label file "
        f"(<subject>/<session>/<recording>/<camera>/<frame>.npz): write them with "
        f"`mvbench distill teach COHORT ... --out DIR` first"
    ]
    assert "[gate]" not in err and not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    "option, want",
    [
        ("--published", "is a folder; give the published-values file"),
        ("--train-log", "is a folder; give the training log file"),
    ],
)
def test_report_input_that_is_a_folder(base, tmp_path, option, want):
    """Misleading: a folder given as a file said "not found"."""
    root, _ = base
    folder = tmp_path / "a_folder.csv"
    folder.mkdir()
    code, err = cli(
        "report", root / "results", "--baseline", "sapiens", "--out", tmp_path / "r", option, folder
    )
    assert code == 2
    (line,) = error_lines(err)
    assert line.startswith(f"mvbench: error: {folder}: {want}")
    assert not (tmp_path / "r").exists()
