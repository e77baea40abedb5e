"""``mvbench triangulate SESSION_OR_RECORDING --source NAME``: write the 3D reference of recordings.

Writes ``<recording>/triangulated/<source>.npz`` (see :mod:`mvbench.triangulation._io`) and the
per-camera diagnostics ``<recording>/triangulated/<source>.cameras.csv`` for the given recording, or
for every recording of the given session that has ``source`` keypoints. A file made with other
settings is not replaced without ``--force``.
"""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app


def _format_diagnostics(diag) -> list[str]:
    """The printed per-camera table."""
    lines = ["  camera        used  gated  mean px  median px  bias x  bias y  loo bias  mean w  down-w  σ_px"]
    for (name, _n_det, n_gated, n_used, mean, med, bx, by, _mb, loo, _rest, mw, down, sig) in diag.rows():
        lines.append(f"  {name:<12} {n_used:>5} {n_gated:>6} {mean:>8.2f} {med:>10.2f} {bx:>7.2f} {by:>7.2f} "
                     f"{loo:>9.2f} {mw:>7.2f} {down:>7.1%} {sig:>5.1f}")
    return lines


@app.command()
def triangulate(
    target: Path = typer.Argument(..., help="a session folder (all its recordings) or one recording folder"),
    source: str = typer.Option(None, "--source", help="keypoint source to triangulate [default: mvbench.toml's "
                                                       "source, else sapiens]"),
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
    subject: str = typer.Option(None, "--subject", help="with several people per camera: smallest (the infant; "
                                                        "default) | largest | track:N | point:X,Y,Z (world mm); "
                                                        "default: the session's [people] subject, else "
                                                        "mvbench.toml's subject"),
    wait: bool = typer.Option(False, "--wait", help="when another run is triangulating this session, wait for it "
                                                    "(default: exit 2 naming it)"),
) -> None:
    """Triangulate a source's 2D keypoints across the rig into <recording>/triangulated/<source>.npz
    (the published robust method by default) and report each camera's agreement with the result."""
    import time

    import numpy as np

    from mvbench import _atomic
    from mvbench._lock import writer_lock
    from mvbench._outputs import check_output
    from mvbench.cli._defaults import from_settings, settings_for
    from mvbench.cli._kernels import announce_compile
    from mvbench.cohort import resolve_recordings
    from mvbench.people import identity_meta, needs_association, subject_sets
    from mvbench.errors import InputError
    from mvbench.triangulation import (METHODS, SOLVES, camera_diagnostics, describe_method, diagnostics_csv,
                                       failure_counts, on_grid, read_triangulation, smooth_on_grid, stack_cameras,
                                       write_triangulation)
    from mvbench.triangulation import triangulate as run_triangulation
    from mvbench.validation import PREDICT_HINT

    defaults = settings_for(target)
    source = from_settings(source, "source", defaults, "sapiens")
    if method not in METHODS:
        raise InputError(None, f"--method must be one of {', '.join(METHODS)}, got {method!r}")
    if solve not in SOLVES:
        raise InputError(None, f"--solve must be one of {', '.join(SOLVES)}, got {solve!r}")
    if not sigma_mm > 0:  # σ ≤ 0 weights every pair to nothing: every point fails, silently
        raise InputError(None, f"--sigma-mm must be > 0 mm, got {sigma_mm:g}")
    if not 0.0 <= conf_gate <= 1.0:
        raise InputError(None, f"--conf-gate must be a confidence in [0, 1], got {conf_gate:g}")
    if sigma_px is not None and not sigma_px > 0:
        raise InputError(None, f"--sigma-px must be > 0 px (or left out: adaptive), got {sigma_px:g}")
    if not max_gap_s >= 0:
        raise InputError(None, f"--max-gap-s must be ≥ 0 s, got {max_gap_s:g}")
    refined = method == "robust" and refine
    desc = describe_method(method, refined, sigma_mm, conf_gate, sigma_px if refined else None, refine_iters, solve)
    settings = f"{desc}; stride {stride}"
    if temporal is not None:
        if not temporal > 0:
            raise InputError(None, f"--temporal must be a cutoff frequency > 0 Hz, got {temporal}")
        settings += f"; temporal smoothing {temporal:g} Hz, gaps ≤ {max_gap_s:g} s filled"
    from mvbench.people import parse_subject

    if subject is not None:
        parse_subject(subject, "--subject")  # a typo fails before any work
    session, recordings = resolve_recordings(target)
    if temporal is not None and not temporal < session.fps / 2:
        raise InputError(None, f"--temporal {temporal:g} Hz must be below half the frame rate ({session.fps:g} fps in "
                               f"{session.path / 'session.toml'}: < {session.fps / 2:g} Hz)")
    if subject is None and session.subject_rule is None:
        session.subject_rule = from_settings(None, "subject", defaults)
    rule = parse_subject(subject if subject is not None else session.subject_rule,
                         "--subject" if subject is not None else session.path / "session.toml")
    rig = session.rig()
    todo = [r for r in recordings if (r.path / "keypoints" / source).is_dir()]
    if not todo:
        videos = [r for r in recordings if (r.path / "videos").is_dir()]
        raise InputError(target, f"no recording with keypoints/{source}/"
                                 + (f"; {len(videos)} have videos/: {PREDICT_HINT}" if videos else ""))
    for rec in todo:  # a read-only cohort, a file named triangulated: one line before any work
        check_output(rec.path / "triangulated", "the output folder", "dir")
    with writer_lock(session.path, "mvbench triangulate", wait=wait, name=".mvbench.triangulate.lock",
                     what=f"the triangulations of {session.path}"):
        for rec in todo:  # check every existing output before writing any, so nothing is half-done
            out = rec.path / "triangulated" / f"{source}.npz"
            if out.exists() and not force:
                try:
                    old = str(read_triangulation(out)[1].get("settings", ""))
                except InputError:
                    old = "(unreadable)"
                if old not in (settings, f"{settings}; subject {rule}"):
                    raise InputError(out, f"made with other settings ({old or 'not recorded'}); "
                                          f"pass --force to replace it with: {settings}")
        # compile / load the cached kernels before timing, so points/s is the triangulation's own rate
        cold = announce_compile(["triangulation"])
        t0 = time.perf_counter()
        run_triangulation(rig, np.zeros((len(rig), 1, 3)), method=method, solve=solve)
        if cold:
            typer.echo(f"kernels compiled in {time.perf_counter() - t0:.1f} s (not in the rates below)", err=True)
        for rec in todo:
            kpsets = {}
            for cam in session.cameras:
                kp = rec.load(source, cam)  # InputError naming the file when missing or corrupt
                if stride > 1:
                    kp = kp.select_frames(kp.frame_index % stride == 0)
                kpsets[cam] = kp
            ident, rec_settings = None, settings
            if needs_association(list(kpsets.values())):  # several people: keep the subject's detections
                frames = np.unique(np.concatenate([kp.frame_index for kp in kpsets.values()]))
                subject_sets_, ident = subject_sets(rig, list(kpsets.values()), frames, session.fps, rule, where=rec.id)
                kpsets = dict(zip(kpsets, subject_sets_))
                rec_settings = f"{settings}; subject {rule}"
            kp2d, frames, layout = stack_cameras(kpsets, lambda n: rec.keypoint_path(source, n))
            id_frames = frames
            t0 = time.perf_counter()
            tri = run_triangulation(rig, kp2d, method=method, sigma_mm=sigma_mm, conf_gate=conf_gate, refine=refined,
                                    sigma_px=sigma_px, refine_iters=refine_iters, solve=solve)
            dt = time.perf_counter() - t0
            if temporal is not None:
                tri, grid = smooth_on_grid(tri, frames, session.fps, temporal, max_gap_s)
                kp2d, frames = on_grid(kp2d, frames, grid), grid
            out = rec.path / "triangulated" / f"{source}.npz"
            sig = tri.sigma_px if tri.sigma_px is not None else np.full(len(rig), np.nan)
            write_triangulation(out, tri, frames, layout, rig.names, method=method, sigma_mm=sigma_mm,
                                conf_gate=conf_gate, refine=refined, sigma_px=sig,
                                refine_iters=refine_iters if refined else 0, solve=solve, stride=stride,
                                temporal_hz=np.nan if temporal is None else temporal, settings=rec_settings,
                                **({} if ident is None else identity_meta(ident, id_frames)))
            diag = camera_diagnostics(rig, kp2d, tri, conf_gate)
            csv_path = out.with_name(f"{source}.cameras.csv")
            _atomic.write_text(csv_path, diagnostics_csv(diag))
            cnt = failure_counts(kp2d, tri)  # joints no camera ever detects are not failures
            never = (f"; {cnt.never_detected} of {cnt.joints} keypoints never detected by {source} (not counted)"
                     if cnt.never_detected else "")
            typer.echo(f"{rec.id}: {len(frames)} frames × {cnt.joints} keypoints, {cnt.points:,} points at "
                       f"{cnt.points / max(dt, 1e-9):,.0f} points/s ({desc}); {cnt.failed} failed ({cnt.too_few_cameras} "
                       f"with < 2 usable cameras, {cnt.degenerate} degenerate){never} → {out}")
            for line in _format_diagnostics(diag):
                typer.echo(line)
            for _, line in diag.bias_warnings():
                typer.echo(f"  {line}")
            typer.echo(f"  per-camera table → {csv_path}")
            if ident is not None:
                tracks_path = out.with_name(f"{source}.tracks.csv")
                _atomic.write_text(tracks_path, ident.tracks_csv())
                typer.echo(f"  several people: {ident.describe()}; tracks → {tracks_path}")
                for w in ident.warnings:
                    typer.echo(f"warning: {w}", err=True)
