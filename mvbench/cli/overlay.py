"""``mvbench overlay RECORDING --source NAME [--model SPEC] --frames N[,M...] --out DIR``.

For each chosen frame, one PNG (``DIR/<recording id>_frame<N>.png``, ``/`` → ``_``) tiling every
camera: the detections, the reference reprojected through the full lens model and the residual
lines coloured by their length (:mod:`mvbench.overlay`). The reference is
``<recording>/triangulated/<source>.npz`` when it holds the frame, else the source's 2D
triangulated on the spot with the published method. The detections drawn are the source's, or
``--model``'s 2D when given (its residuals against the reference). ``--frames`` takes numbers and
inclusive ranges (``0,10,100-160``); ``--mp4`` writes the chosen frames, in order, as one short video
(``DIR/<recording id>_frames<first>-<last>.mp4`` at ``--fps``) instead of the PNGs.
"""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app


def _frames(text: str) -> list[int]:
    from mvbench.errors import InputError

    frames: list[int] = []
    try:
        for part in (t.strip() for t in text.split(",")):
            if not part:
                continue
            lo, sep, hi = part.partition("-")
            if sep and (not lo or int(hi) < int(lo)):
                raise ValueError(part)
            frames += list(range(int(lo), int(hi) + 1)) if sep else [int(lo)]
    except ValueError:
        raise InputError(None, f"--frames must be comma-separated frame numbers or ranges A-B, got {text!r}") from None
    if not frames or min(frames) < 0:
        raise InputError(None, f"--frames must be non-negative frame numbers, got {text!r}")
    return list(dict.fromkeys(frames))  # in the order given, each once


@app.command()
def overlay(
    recording: Path = typer.Argument(..., help="a recording folder inside a session"),
    source: str = typer.Option("sapiens", "--source", help="keypoint source of the reference"),
    model: str = typer.Option(None, "--model", help="draw this model's 2D against the reference (a model SPEC)"),
    frames: str = typer.Option(..., "--frames", help="frame numbers, comma-separated (e.g. 0,120,300)"),
    out: Path = typer.Option(..., "--out", help="output folder for the PNGs"),
    tile_width: int = typer.Option(960, "--tile-width", min=64, help="width of each camera's tile, px"),
    conf_gate: float = typer.Option(0.5, "--conf-gate", help="detections below this are not drawn"),
    mp4: bool = typer.Option(False, "--mp4", help="write the frames as one MP4 instead of one PNG each"),
    fps: float = typer.Option(10.0, "--fps", min=0.1, help="frame rate of the --mp4 video"),
) -> None:
    """Draw detections, the reprojected 3D reference and their residuals per camera, one tiled PNG per frame."""
    import cv2
    import numpy as np

    from mvbench import _atomic
    from mvbench.cohort import resolve_recordings
    from mvbench.errors import InputError
    from mvbench.overlay import overlay_frame, read_video_frame
    from mvbench.video import write_video
    from mvbench.triangulation import read_triangulation, stack_cameras, triangulate

    wanted = np.array(_frames(frames), dtype=np.int64)
    session, recs = resolve_recordings(recording)
    if len(recs) != 1 or (recording / "session.toml").exists():
        raise InputError(recording, "give one recording folder, not a session")
    rec = recs[0]
    rig = session.rig()
    kpsets = {cam: rec.load(source, cam) for cam in session.cameras}
    kp2d, fidx, layout = stack_cameras(kpsets, lambda n: rec.keypoint_path(source, n))
    missing = [int(f) for f in wanted if f not in set(fidx.tolist())]
    if missing:
        raise InputError(rec.keypoint_path(source, session.cameras[0]).parent,
                         f"frame(s) {', '.join(map(str, missing))} not in the {source} keypoints")
    sel = np.searchsorted(fidx, wanted)
    tri_path = rec.path / "triangulated" / f"{source}.npz"
    points = None
    if tri_path.exists():
        tri, meta = read_triangulation(tri_path)
        where = {int(f): i for i, f in enumerate(meta["frame_index"])}
        if all(int(f) in where for f in wanted) and tri.points.shape[1] == kp2d.shape[2]:
            points = tri.points[[where[int(f)] for f in wanted]]
            how = f"{tri_path.name} ({meta.get('settings', meta.get('method', ''))})"
    if points is None:
        with np.errstate(all="ignore"):
            points = triangulate(rig, kp2d[:, sel]).points
        how = f"{source} triangulated now (published method)"
    drawn = kp2d[:, sel]
    if model is not None:
        from mvbench.evaluate.harness import resolve_models
        from mvbench.layouts import convert

        (_, src), = resolve_models([model])
        drawn = np.full(drawn.shape, np.nan)
        for c, cam in enumerate(session.cameras):
            pred = src.predict(rec, cam, wanted)
            if pred is None:
                continue
            kp = convert(pred.keypoints, pred.layout, layout)
            have = np.isin(wanted, pred.frame_index)
            order = np.argsort(pred.frame_index, kind="stable")
            at = order[np.searchsorted(pred.frame_index, wanted[have], sorter=order)]
            drawn[c, have] = kp[at]
    out.mkdir(parents=True, exist_ok=True)
    stem = rec.id.replace("/", "_")

    def frame_image(t: int, f: int) -> np.ndarray:
        backgrounds = [read_video_frame(rec.video_path(cam), int(f)) if rec.video_path(cam).exists() else None
                       for cam in session.cameras]
        return overlay_frame(rig, drawn[:, t], points[t], backgrounds, conf_gate, tile_width=tile_width)

    if mp4:
        path = out / f"{stem}_frames{int(wanted[0])}-{int(wanted[-1])}.mp4"
        write_video(path, (frame_image(t, f) for t, f in enumerate(wanted)), fps, codec="h264")  # plays in browsers
        typer.echo(f"{path} ({len(wanted)} frames at {fps:g} fps, {len(session.cameras)} cameras; reference: {how})")
        return out
    for t, f in enumerate(wanted):
        img = frame_image(t, f)
        ok, buf = cv2.imencode(".png", img)
        if not ok:
            raise InputError(out, "PNG encoding failed")
        path = out / f"{stem}_frame{int(f)}.png"
        _atomic.write_bytes(path, buf.tobytes())
        typer.echo(f"{path} ({len(session.cameras)} cameras; reference: {how})")
