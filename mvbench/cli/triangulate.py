"""``mvbench triangulate SESSION_OR_RECORDING --source NAME``: write the 3D reference of recordings.

Writes ``<recording>/triangulated/<source>.npz`` (see :mod:`mvbench.triangulation._io`) and the
per-camera diagnostics ``<recording>/triangulated/<source>.cameras.csv`` for the given recording, or
for every recording of the given session that has ``source`` keypoints. A file made with other
settings is not replaced without ``--force``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from mvbench.cli import app

if TYPE_CHECKING:
    import numpy as np
    from jaxtyping import Float, Int

    from mvbench.keypoints import KeypointSet


def _resolve(path: Path):
    """``(session, [recordings])`` for a session folder or a recording folder."""
    from mvbench.cohort import read_session
    from mvbench.errors import InputError

    path = path.resolve()
    if not path.is_dir():
        raise InputError(path, "not a directory")
    if (path / "session.toml").exists():
        session = read_session(path)
        return session, session.recordings
    if (path.parent / "session.toml").exists():
        session = read_session(path.parent)
        recs = [r for r in session.recordings if r.path.resolve() == path]
        if not recs:
            raise InputError(path, "recording has no keypoints/ or videos/ folder")
        return session, recs
    raise InputError(path, "neither a session (no session.toml) nor a recording inside one")


def stack_cameras(kpsets: dict[str, KeypointSet], path_of: Callable[[str], Path],
                  ) -> tuple[Float[np.ndarray, "cams frames joints 3"], Int[np.ndarray, " frames"], str]:
    """Align per-camera keypoint sets by ``frame_index`` into ``[C, T, J, 3]``.

    Frames missing in a camera are NaN there. Returns ``(keypoints, frame_index, layout)``.

    Raises:
        InputError: layouts differ across cameras (naming the first mismatching file).
    """
    import numpy as np

    from mvbench.errors import InputError

    names = list(kpsets)
    layout = kpsets[names[0]].layout
    for n in names[1:]:
        if kpsets[n].layout != layout:
            raise InputError(path_of(n), f"layout {kpsets[n].layout} differs from {layout} of camera {names[0]}")
    frames = np.unique(np.concatenate([kpsets[n].frame_index for n in names]))
    J = kpsets[names[0]].keypoints.shape[1]
    out = np.full((len(names), len(frames), J, 3), np.nan)
    for c, n in enumerate(names):
        out[c, np.searchsorted(frames, kpsets[n].frame_index)] = kpsets[n].keypoints
    return out, frames, layout


def _format_diagnostics(diag) -> list[str]:
    """The printed per-camera table."""
    lines = ["  camera        used  gated  mean px  median px  bias x  bias y  loo bias  mean w  down-w  σ_px"]
    for (name, _n_det, n_gated, n_used, mean, med, bx, by, _mb, loo, _rest, mw, down, sig) in diag.rows():
        lines.append(f"  {name:<12} {n_used:>5} {n_gated:>6} {mean:>8.2f} {med:>10.2f} {bx:>7.2f} {by:>7.2f} "
                     f"{loo:>9.2f} {mw:>7.2f} {down:>7.1%} {sig:>5.1f}")
    return lines


def _diagnostics_csv(diag) -> str:
    import csv
    import io

    buf = io.StringIO()
    wr = csv.writer(buf, lineterminator="\n")
    wr.writerow(diag.COLUMNS)
    for row in diag.rows():
        wr.writerow([row[0]] + [f"{v:.6g}" if isinstance(v, float) else int(v) for v in row[1:]])
    return buf.getvalue()


def _temporal(tri, frames, fps: float, cutoff_hz: float, max_gap_s: float):
    """Smooth ``tri`` on the regular grid of its frames (missing frames become gaps)."""
    import dataclasses

    import numpy as np

    from mvbench.triangulation._temporal import smooth_trajectories

    step = int(np.gcd.reduce(np.diff(frames))) if len(frames) > 1 else 1
    grid = np.arange(frames[0], frames[-1] + 1, step) if len(frames) else frames
    pos = (frames - frames[0]) // step if len(frames) else frames
    T, J = len(grid), tri.points.shape[1]
    pts, conf = np.full((T, J, 3), np.nan), np.zeros((T, J))
    w, ncam = np.zeros((tri.weights.shape[0], T, J)), np.zeros((T, J), dtype=np.int64)
    pts[pos], conf[pos], w[:, pos], ncam[pos] = tri.points, np.nan_to_num(tri.confidence), tri.weights, tri.n_cameras
    sm = smooth_trajectories(pts, conf, fps / step, cutoff_hz, max_gap_s)
    return dataclasses.replace(tri, points=sm, weights=w, confidence=np.where(conf > 0, conf, np.nan),
                               n_cameras=ncam, n_failed=int(np.isnan(sm[..., 0]).sum())), grid


def _on_grid(kp2d, frames, grid):
    """``kp2d [C, T, J, 3]`` at ``frames`` placed onto ``grid`` (NaN where absent)."""
    import numpy as np

    out = np.full((kp2d.shape[0], len(grid)) + kp2d.shape[2:], np.nan)
    out[:, np.searchsorted(grid, frames)] = kp2d
    return out


@app.command()
def triangulate(
    target: Path = typer.Argument(..., help="a session folder (all its recordings) or one recording folder"),
    source: str = typer.Option("sapiens", "--source", help="keypoint source to triangulate"),
    method: str = typer.Option("robust", "--method", help="robust | dlt"),
    sigma_mm: float = typer.Option(150.0, "--sigma-mm", help="σ of the robust pair weighting, mm"),
    conf_gate: float = typer.Option(0.5, "--conf-gate", help="detections with lower confidence are removed"),
    refine: bool = typer.Option(False, "--refine", help="opt in to the pixel refinement after the published method"),
    sigma_px: float = typer.Option(None, "--sigma-px", help="fixed σ of the pixel refinement, px (default: "
                                                            "adaptive per camera)"),
    refine_iters: int = typer.Option(2, "--refine-iters", min=1, help="pixel refinement rounds"),
    solve: str = typer.Option("homogeneous", "--solve", help="homogeneous (the published DLT) | inhomogeneous"),
    stride: int = typer.Option(1, "--stride", min=1, help="keep frames with frame_index % stride == 0"),
    force: bool = typer.Option(False, "--force", help="replace a triangulation made with other settings"),
    temporal: float = typer.Option(None, "--temporal", help="optional (never the published protocol): robust "
                                                            "temporal smoothing and gap filling, cutoff in Hz"),
    max_gap_s: float = typer.Option(0.5, "--max-gap-s", help="with --temporal: longest gap filled, s"),
) -> None:
    """Triangulate a source's 2D keypoints across the rig into <recording>/triangulated/<source>.npz
    (the published robust method by default) and report each camera's agreement with the result."""
    import time

    import numpy as np

    from mvbench import _atomic
    from mvbench.errors import InputError
    from mvbench.triangulation import METHODS, SOLVES, describe_method, read_triangulation
    from mvbench.triangulation import triangulate as run_triangulation
    from mvbench.triangulation import write_triangulation
    from mvbench.triangulation._diagnostics import camera_diagnostics

    if method not in METHODS:
        raise InputError(None, f"--method must be one of {', '.join(METHODS)}, got {method!r}")
    if solve not in SOLVES:
        raise InputError(None, f"--solve must be one of {', '.join(SOLVES)}, got {solve!r}")
    refined = method == "robust" and refine
    desc = describe_method(method, refined, sigma_mm, conf_gate, sigma_px if refined else None, refine_iters, solve)
    settings = f"{desc}; stride {stride}"
    if temporal is not None:
        if not temporal > 0:
            raise InputError(None, f"--temporal must be a cutoff frequency > 0 Hz, got {temporal}")
        settings += f"; temporal smoothing {temporal:g} Hz, gaps ≤ {max_gap_s:g} s filled"
    session, recordings = _resolve(target)
    rig = session.rig()
    todo = [r for r in recordings if (r.path / "keypoints" / source).is_dir()]
    if not todo:
        raise InputError(target, f"no recording with keypoints/{source}/")
    for rec in todo:  # check every existing output before writing any, so nothing is half-done
        out = rec.path / "triangulated" / f"{source}.npz"
        if out.exists() and not force:
            try:
                old = str(read_triangulation(out)[1].get("settings", ""))
            except InputError:
                old = "(unreadable)"
            if old != settings:
                raise InputError(out, f"made with other settings ({old or 'not recorded'}); "
                                      f"pass --force to replace it with: {settings}")
    # compile / load the cached kernels before timing, so points/s is the triangulation's own rate
    run_triangulation(rig, np.zeros((len(rig), 1, 3)), method=method, solve=solve)
    for rec in todo:
        kpsets = {}
        for cam in session.cameras:
            kp = rec.load(source, cam)  # InputError naming the file when missing or corrupt
            if stride > 1:
                kp = kp.select_frames(kp.frame_index % stride == 0)
            kpsets[cam] = kp
        kp2d, frames, layout = stack_cameras(kpsets, lambda n: rec.keypoint_path(source, n))
        t0 = time.perf_counter()
        tri = run_triangulation(rig, kp2d, method=method, sigma_mm=sigma_mm, conf_gate=conf_gate, refine=refined,
                                sigma_px=sigma_px, refine_iters=refine_iters, solve=solve)
        dt = time.perf_counter() - t0
        if temporal is not None:
            tri, grid = _temporal(tri, frames, session.fps, temporal, max_gap_s)
            kp2d, frames = _on_grid(kp2d, frames, grid), grid
        out = rec.path / "triangulated" / f"{source}.npz"
        sig = tri.sigma_px if tri.sigma_px is not None else np.full(len(rig), np.nan)
        write_triangulation(out, tri, frames, layout, rig.names, method=method, sigma_mm=sigma_mm,
                            conf_gate=conf_gate, refine=refined, sigma_px=sig,
                            refine_iters=refine_iters if refined else 0, solve=solve, stride=stride,
                            temporal_hz=np.nan if temporal is None else temporal, settings=settings)
        diag = camera_diagnostics(rig, kp2d, tri, conf_gate)
        csv_path = out.with_name(f"{source}.cameras.csv")
        _atomic.write_text(csv_path, _diagnostics_csv(diag))
        # joints no camera ever detects (e.g. a layout's face the source does not produce) are not failures
        seen = (np.isfinite(kp2d[..., :2]).all(-1) & (np.nan_to_num(kp2d[..., 2]) > 0)).any(axis=(0, 1))
        T, J = tri.points.shape[:2]
        failed = np.isnan(tri.points[..., 0])[:, seen]
        n_fail, n = int(failed.sum()), int(seen.sum()) * T
        n_two = int((tri.n_cameras[:, seen] < 2).sum())
        never = f"; {J - int(seen.sum())} of {J} keypoints never detected by {source} (not counted)" if not seen.all() else ""
        typer.echo(f"{rec.id}: {len(frames)} frames × {J} keypoints, {n:,} points at {n / max(dt, 1e-9):,.0f} "
                   f"points/s ({desc}); {n_fail} failed ({n_two} with < 2 usable cameras, {n_fail - n_two} "
                   f"degenerate){never} → {out}")
        for line in _format_diagnostics(diag):
            typer.echo(line)
        for c in diag.biased_cameras():
            typer.echo(f"  camera {diag.names[c]}: residuals biased by {diag.loo_bias_px[c]:.1f} px against the other "
                       f"cameras' points (which agree among themselves to {diag.rest_bias_px[c]:.1f} px) — "
                       f"its calibration disagrees with the detections; consider recalibrating it")
        typer.echo(f"  per-camera table → {csv_path}")
