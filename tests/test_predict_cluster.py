"""`mvbench predict` on Dask: `--workers 2` and a test-started LocalCluster reached through
`--scheduler` write the single-process run's files bit for bit (relative model and boxes paths
included); a worker SIGKILLed mid-file costs only that file, redone by the one retry; a task whose
worker dies every time is reported after its retry while the others finish."""

from __future__ import annotations

import os
import shutil
import signal
import threading
import time

import numpy as np
import pytest

from mvbench.cli import main

import models_util as tm
from models_util import IMAGENET as NORM

CAMERAS = 2


@pytest.fixture(scope="module")
def cluster():
    """A LocalCluster of 2 single-thread worker processes, Dask's own retries off, so a file whose
    worker died is finished only by mvbench's retry."""
    import dask
    from distributed import Client, LocalCluster

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        lc = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0")
    client = Client(lc)
    yield lc.scheduler_address, client
    client.close()
    lc.close()


@pytest.fixture(scope="module")
def study(tmp_path_factory, cluster):
    """A rendered synthetic cohort (2 recordings × 2 cameras × 24 frames), the ~1.9 GFLOP conv model
    (a file takes long enough to be killed mid-way), boxes with two people on some frames, and the
    single-process reference runs."""
    from mvbench.synth import SynthConfig, write_cohort
    from mvbench.synth.video import render_cohort_videos

    root = tmp_path_factory.mktemp("cluster_study")
    write_cohort(
        root / "c",
        SynthConfig(
            subjects=2,
            train_subjects=0,
            recordings_per_session=1,
            frames=24,
            cameras=CAMERAS,
            image_size=(320, 240),
            seed=5,
        ),
    )
    assert render_cohort_videos(root / "c") == 2 * CAMERAS
    (root / "models").mkdir()
    tm.conv_model(root / "models" / "conv.onnx", 17, (192, 256))
    rows = ["recording,camera,frame,x0,y0,x1,y1,score"]
    for rec in ("infant01/s1/rec01", "infant02/s1/rec01"):
        for cam in ("cam01", "cam02"):
            rows += [f"{rec},{cam},{f},{40 + f},30,{200 + f},220,0.9" for f in range(0, 24, 2)]
            rows += [f"{rec},{cam},{f},150,60,300,230,0.6" for f in range(0, 24, 6)]  # a second person
    (root / "models" / "boxes.csv").write_text("\n".join(rows) + "\n")
    spec = f"onnx:{root / 'models' / 'conv.onnx'}:layout=coco17:batch=4:{NORM}"
    assert (
        main(
            [
                "predict",
                str(root / "c"),
                "--model",
                spec,
                "--out-source",
                "ref",
                "--frames",
                "all",
                "--boxes",
                "keypoints:sapiens",
                "--no-progress",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "predict",
                str(root / "c"),
                "--model",
                spec,
                "--out-source",
                "ref_csv",
                "--frames",
                "all",
                "--boxes",
                str(root / "models" / "boxes.csv"),
                "--no-progress",
            ]
        )
        == 0
    )
    return root, spec


def _copy(study, tmp_path, sources=("ref",)):
    root, spec = study
    cohort = tmp_path / "c"
    skip = [s for s in ("ref", "ref_csv") if s not in sources]
    shutil.copytree(root / "c", cohort, ignore=shutil.ignore_patterns(*skip))
    return cohort, spec


def _assert_same_files(cohort, a: str, b: str, n: int = 2 * CAMERAS) -> int:
    files = sorted(cohort.glob(f"*/*/*/keypoints/{b}/*.npz"))
    assert len(files) == n
    for fb in files:
        fa = fb.parent.parent / a / fb.name
        with np.load(fa) as za, np.load(fb) as zb:
            assert sorted(za.files) == sorted(zb.files)
            for key in za.files:
                x, y = za[key], zb[key]
                assert x.dtype == y.dtype and x.shape == y.shape
                assert x.tobytes() == y.tobytes(), (fa.name, key)  # bit for bit, NaNs included
    assert not list(cohort.glob(f"*/*/*/keypoints/{b}/.*.tmp"))
    return len(files)


def test_workers_2_write_the_single_process_files(study, tmp_path, capsys):
    cohort, spec = _copy(study, tmp_path)
    capsys.readouterr()
    assert (
        main(
            [
                "predict",
                str(cohort),
                "--model",
                spec,
                "--out-source",
                "w2",
                "--frames",
                "all",
                "--boxes",
                "keypoints:sapiens",
                "--workers",
                "2",
                "--no-progress",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "model ran on onnxruntime CPUExecutionProvider (4 file(s), on 2 local worker(s))" in out
    # the same model stamp and inputs digest: a later single-process run keeps every file
    _assert_same_files(cohort, "ref", "w2")
    assert (
        main(
            [
                "predict",
                str(cohort),
                "--model",
                spec,
                "--out-source",
                "w2",
                "--frames",
                "all",
                "--boxes",
                "keypoints:sapiens",
                "--no-progress",
            ]
        )
        == 0
    )
    assert "0 file(s) written (0 frames), 4 kept" in capsys.readouterr().out


def test_scheduler_with_relative_paths_and_several_people(study, cluster, tmp_path, monkeypatch, capsys):
    """The model and boxes given relative to a working directory the workers do not share; boxes
    with two people on some frames (the several-people form) through the cluster."""
    address, _ = cluster
    cohort, spec = _copy(study, tmp_path, ("ref_csv",))
    root, _ = study
    monkeypatch.chdir(root)  # the workers were started elsewhere
    relative = spec.replace(str(root / "models" / "conv.onnx"), "models/conv.onnx")
    assert relative != spec
    assert (
        main(
            [
                "predict",
                str(cohort),
                "--model",
                relative,
                "--out-source",
                "sch",
                "--frames",
                "all",
                "--boxes",
                "models/boxes.csv",
                "--scheduler",
                address,
                "--no-progress",
            ]
        )
        == 0
    )
    assert "4 file(s) written (96 frames)" in capsys.readouterr().out
    _assert_same_files(cohort, "ref_csv", "sch")
    with np.load(next(cohort.glob("infant01/*/*/keypoints/sch/cam01.npz"))) as z:
        assert z["keypoints"].shape == (24, 2, 17, 3) and z["bbox"].shape == (24, 2, 4)
        assert np.isfinite(z["bbox"][::6]).all() and np.isnan(z["bbox"][1::2]).all()  # 2, 0 people
        assert np.allclose(z["box_score"][0], [0.9, 0.6])


def _kill_a_running_worker(client, seen: dict, stop: threading.Event) -> None:
    """SIGKILL the first worker seen running a predict task (and note which task and which files
    existed then)."""

    def executing(dask_worker):
        return os.getpid(), [str(ts.key) for ts in dask_worker.state.executing]

    while not stop.is_set():
        for pid, keys in client.run(executing).values():
            running = [k for k in keys if k.startswith("mvbench-predict")]
            if running:
                seen["key"], seen["files"] = running[0], set(seen["glob"]())
                os.kill(pid, signal.SIGKILL)
                return
        time.sleep(0.01)


def test_a_worker_killed_mid_file_costs_only_that_file(study, cluster, tmp_path, capsys):
    address, client = cluster
    cohort, spec = _copy(study, tmp_path)
    client.wait_for_workers(2, timeout=60)
    seen = {"glob": lambda: sorted(p.relative_to(cohort) for p in cohort.glob("*/*/*/keypoints/kill/*.npz"))}
    stop = threading.Event()
    killer = threading.Thread(target=_kill_a_running_worker, args=(client, seen, stop), daemon=True)
    killer.start()
    try:
        code = main(
            [
                "predict",
                str(cohort),
                "--model",
                spec,
                "--out-source",
                "kill",
                "--frames",
                "all",
                "--boxes",
                "keypoints:sapiens",
                "--scheduler",
                address,
                "--no-progress",
            ]
        )
    finally:
        stop.set()
        killer.join()
    assert code == 0 and "key" in seen
    run, index, attempt = seen["key"].rsplit("-", 3)[1:]
    assert attempt == "1"
    jobs = sorted(p.relative_to(cohort) for p in cohort.glob("*/*/*/videos/*.mp4"))
    killed = (
        jobs[int(index)].parent.parent / "keypoints" / "kill" / jobs[int(index)].name.replace(".mp4", ".npz")
    )
    assert killed not in seen["files"]  # it was interrupted before its file was written …
    assert "4 file(s) written (96 frames)" in capsys.readouterr().out
    _assert_same_files(cohort, "ref", "kill")  # … and redone: every file as the uninterrupted run's


def test_a_task_whose_worker_always_dies_is_reported_after_one_retry(cluster):
    from mvbench.models.cluster import ClusterOptions, run_tasks

    address, client = cluster
    client.wait_for_workers(2, timeout=60)

    def task(job):
        if job == 2:
            os.kill(os.getpid(), signal.SIGKILL)  # as the kernel's OOM killer would
        return job * 10

    results = {}
    failed = run_tasks(
        task, [0, 1, 2, 3], ClusterOptions(scheduler=address), lambda j, r: results.update({j: r})
    )
    assert results == {0: 0, 1: 10, 3: 30}
    assert [(f.job, f.attempts) for f in failed] == [(2, 2)]


def test_distill_teach_on_the_cluster_writes_the_same_cache(study, cluster, tmp_path, capsys):
    address, _ = cluster
    cohort, _ = _copy(study, tmp_path, ())
    for video in cohort.glob("infant02/*/*/videos/*.mp4"):
        video.unlink()
    wh = (192, 256)
    pose = (
        f"onnx:{tm.peak_model(tmp_path / 'pose.onnx', 308, wh, 'heatmap')}:layout=goliath308:batch=2:{NORM}"
    )
    specs = [
        f"--{t}=onnx:{tm.dense_model(tmp_path / f'{t}.onnx', wh, t)}:{NORM}"
        for t in ("depth", "normals", "seg")
    ]
    args = ["distill", "teach", str(cohort), "--pose", pose, *specs, "--device", "cpu"]
    assert main(args + ["--out", str(tmp_path / "here")]) == 0
    assert main(args + ["--out", str(tmp_path / "there"), "--scheduler", address]) == 0
    out = capsys.readouterr().out
    assert out.count("pose model ran on onnxruntime CPUExecutionProvider (2 video(s))") == 2
    here = sorted(p.relative_to(tmp_path / "here") for p in (tmp_path / "here").rglob("*.npz"))
    assert len(here) == 2 * 3  # 2 videos × frames 0, 10, 20
    assert here == sorted(p.relative_to(tmp_path / "there") for p in (tmp_path / "there").rglob("*.npz"))
    for rel in here:
        with np.load(tmp_path / "here" / rel) as a, np.load(tmp_path / "there" / rel) as b:
            assert sorted(a.files) == sorted(b.files)
            assert all(a[k].tobytes() == b[k].tobytes() for k in a.files), rel


def test_a_gpu_per_worker(study, cluster, tmp_path, monkeypatch, capsys):
    """`--workers 2 --gpus-per-worker 1`: worker i gets the i-th visible device as its only one and
    the resource GPU=1 every task asks for (onnxruntime here is CPU-only, so `--device auto` runs on
    the CPU and says so); a scheduler whose workers offer no GPU is refused before any work."""
    address, _ = cluster
    cohort, spec = _copy(study, tmp_path)
    for video in cohort.glob("infant02/*/*/videos/*.mp4"):
        video.unlink()  # 2 files: one for each worker
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "5,7")
    capsys.readouterr()
    assert (
        main(
            [
                "predict",
                str(cohort),
                "--model",
                spec,
                "--out-source",
                "gpu",
                "--frames",
                "all",
                "--boxes",
                "keypoints:sapiens",
                "--workers",
                "2",
                "--gpus-per-worker",
                "1",
                "--device",
                "auto",
                "--no-progress",
            ]
        )
        == 0
    )
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("model ran on")]
    assert sorted(line.split("(CUDA_VISIBLE_DEVICES=")[1][0] for line in lines) == ["5", "7"]
    assert all(line.startswith("model ran on onnxruntime CPUExecutionProvider") for line in lines)
    _assert_same_files(cohort, "ref", "gpu", 2)
    assert (
        main(
            [
                "predict",
                str(cohort),
                "--model",
                spec,
                "--out-source",
                "gpu2",
                "--scheduler",
                address,
                "--gpus-per-worker",
                "1",
                "--no-progress",
            ]
        )
        == 2
    )
    assert "no worker offers GPU=1" in capsys.readouterr().err
    assert (
        main(
            [
                "predict",
                str(cohort),
                "--model",
                spec,
                "--out-source",
                "gpu3",
                "--workers",
                "3",
                "--gpus-per-worker",
                "1",
                "--no-progress",
            ]
        )
        == 2
    )
    assert "needs 3 GPU(s); 2 visible (5, 7)" in capsys.readouterr().err
