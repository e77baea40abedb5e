"""``mvbench triangulate SESSION_OR_RECORDING --source NAME``: write the 3D reference of recordings.

Writes ``<recording>/triangulated/<source>.npz`` (see :mod:`mvbench.triangulation._io`) for the
given recording, or for every recording of the given session that has ``source`` keypoints.
"""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app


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


def stack_cameras(kpsets: dict, path_of) -> tuple:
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


@app.command()
def triangulate(
    target: Path = typer.Argument(..., help="a session folder (all its recordings) or one recording folder"),
    source: str = typer.Option("sapiens", "--source", help="keypoint source to triangulate"),
    method: str = typer.Option("robust", "--method", help="robust | dlt"),
    sigma_mm: float = typer.Option(150.0, "--sigma-mm", help="σ of the robust pair weighting, mm"),
    conf_gate: float = typer.Option(0.5, "--conf-gate", help="detections with lower confidence are removed"),
    no_refine: bool = typer.Option(False, "--no-refine", help="the published method exactly (no pixel refinement)"),
    sigma_px: float = typer.Option(10.0, "--sigma-px", help="σ of the pixel refinement, px"),
    refine_iters: int = typer.Option(2, "--refine-iters", min=1, help="pixel refinement rounds"),
    stride: int = typer.Option(1, "--stride", min=1, help="keep frames with frame_index % stride == 0"),
) -> None:
    """Triangulate a source's 2D keypoints across the rig into <recording>/triangulated/<source>.npz."""
    import time

    import numpy as np

    from mvbench.errors import InputError
    from mvbench.triangulation import METHODS, triangulate as run_triangulation, write_triangulation

    if method not in METHODS:
        raise InputError(None, f"--method must be one of {', '.join(METHODS)}, got {method!r}")
    session, recordings = _resolve(target)
    rig = session.rig()
    todo = [r for r in recordings if (r.path / "keypoints" / source).is_dir()]
    if not todo:
        raise InputError(target, f"no recording with keypoints/{source}/")
    for rec in todo:
        kpsets = {}
        for cam in session.cameras:
            kp = rec.load(source, cam)  # InputError naming the file when missing or corrupt
            if stride > 1:
                kp = kp.select_frames(kp.frame_index % stride == 0)
            kpsets[cam] = kp
        kp2d, frames, layout = stack_cameras(kpsets, lambda n: rec.keypoint_path(source, n))
        t0 = time.perf_counter()
        tri = run_triangulation(rig, kp2d, method=method, sigma_mm=sigma_mm, conf_gate=conf_gate,
                                refine=not no_refine, sigma_px=sigma_px, refine_iters=refine_iters)
        dt = time.perf_counter() - t0
        out = rec.path / "triangulated" / f"{source}.npz"
        refined = method == "robust" and not no_refine
        write_triangulation(out, tri, frames, layout, rig.names, method=method, sigma_mm=sigma_mm,
                            conf_gate=conf_gate, refine=not no_refine, sigma_px=sigma_px if refined else np.nan,
                            refine_iters=refine_iters if refined else 0)
        n = tri.points.shape[0] * tri.points.shape[1]
        typer.echo(f"{rec.id}: {len(frames)} frames × {tri.points.shape[1]} keypoints, "
                   f"{n / max(dt, 1e-9):,.0f} points/s, {tri.n_failed} of {n} failed (< 2 cameras) → {out}")
