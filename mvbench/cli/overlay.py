"""``mvbench overlay RECORDING --source NAME [--model SPEC] --frames N[,M...] --out DIR``.

For each chosen frame, one PNG (``DIR/<recording id>_frame<N>.png``, ``/`` → ``_``) tiling every
camera: the detections and the reference reprojected through the full lens model, each joined by
the layout's bones, the residual lines coloured by their length, each tile's caption and border in
its camera's agreement colour, and a legend (:mod:`mvbench.overlay`). The reference is
``<recording>/triangulated/<source>.npz`` when it holds the frame, else the source's 2D
triangulated on the spot with the published method. The detections drawn are the source's, or
``--model``'s 2D when given (its residuals against the reference). With several people per camera
the subject's detections are drawn against the reference and the other people as magenta crosses:
the subject as the triangulation file's identity decisions have it (else associated now), a model's
person as evaluate matches it to the subject. A model of 3D (``trc:``) is drawn as its projection
into each camera. A ``--model`` that draws nothing in any camera is an error naming it (and where
it looked); one that draws in some cameras only says which are empty. ``--frames`` takes numbers and
inclusive ranges (``0,10,100-160``); ``--mp4`` writes the chosen frames, in order, as one short video
(``DIR/<recording id>_frames<first>-<last>.mp4`` at ``--fps``) instead of the PNGs.
"""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app
from mvbench.sources.base import MODEL_SPEC_HELP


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


def _stored_slots(path: Path, frames):
    """The subject's slots ``[C, T]`` on ``frames`` from a triangulation file's identity decisions
    (None when it has none, or not for all of these frames)."""
    import numpy as np

    from mvbench.errors import InputError
    from mvbench.triangulation import read_triangulation

    if not path.exists():
        return None
    try:
        meta = read_triangulation(path)[1]
    except InputError:
        return None
    if "subject_slot" not in meta:
        return None
    have = np.asarray(meta["identity_frame_index"])
    pos = np.clip(np.searchsorted(have, frames), 0, max(len(have) - 1, 0))
    if not len(have) or not np.all(have[pos] == frames):
        return None
    return np.asarray(meta["subject_slot"], dtype=np.int64)[:, pos]


def _others(people, slots):
    """``[C, T, P - 1, J, 3]``: every person of ``people [C, T, P, J, 3]`` but the subject's slot
    (``slots [C, T]``, −1: all of them but the last slot, which is then empty)."""
    import numpy as np

    C, T, P = people.shape[:3]
    keep = np.ones((C, T, P), bool)
    c, t = np.nonzero(slots >= 0)
    keep[c, t, slots[c, t]] = False
    order = np.argsort(~keep, axis=-1, kind="stable")[..., :P - 1]  # the kept slots first
    out = np.take_along_axis(people, order[..., None, None], axis=2)
    dropped = np.take_along_axis(~keep, order, axis=-1)
    out[dropped] = np.nan
    return out


def _projection_drawn(pred):
    """A 3D model's keypoint set with its projections drawn: confidence 1 where a point projects."""
    import dataclasses

    import numpy as np

    kp = np.array(pred.keypoints, dtype=np.float32)
    kp[..., 2] = np.where(np.isfinite(kp[..., :2]).all(-1), 1.0, 0.0)
    return dataclasses.replace(pred, keypoints=kp)


def _check_drawn(model: str, src, rec, cameras: list[str], drawn, wanted, conf_gate: float) -> None:
    """Exit 2 naming ``model`` (and where it looked) when it draws nothing in any camera; a
    warning naming the cameras where it draws nothing when others have something."""
    import numpy as np

    from mvbench.errors import InputError

    has = (np.isfinite(drawn).all(-1) & (drawn[..., 2] >= conf_gate)).any(axis=(1, 2))  # [C]
    frames = ", ".join(str(int(f)) for f in wanted[:6]) + ("…" if len(wanted) > 6 else "")
    if not has.any():
        where = src.searched(rec) if callable(getattr(src, "searched", None)) else rec.path
        raise InputError(None, f"--model {model} draws nothing in {rec.id} at frame(s) {frames}: no output in any "
                               f"camera at or above --conf-gate {conf_gate:g} (looked in {where})")
    if not has.all():
        empty = [c for c, h in zip(cameras, has) if not h]
        typer.echo(f"warning: --model {model} draws nothing in camera(s) {', '.join(empty)} at frame(s) {frames}",
                   err=True)


@app.command()
def overlay(
    recording: Path = typer.Argument(..., help="a recording folder inside a session"),
    source: str = typer.Option(None, "--source", help="keypoint source of the reference [default: mvbench.toml's "
                                                       "source, else sapiens]"),
    model: str = typer.Option(None, "--model", metavar="SPEC", help=f"draw this model's 2D against the reference; "
                                                                    f"{MODEL_SPEC_HELP}"),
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
    from mvbench.cli._defaults import from_settings, settings_for
    from mvbench.cli._progress import steps
    from mvbench.cohort import resolve_recordings
    from mvbench.errors import InputError
    from mvbench.layouts import get_layout
    from mvbench.overlay import overlay_frame, read_video_frame
    from mvbench.people import needs_association, on_frames, parse_subject, stack_people, subject_sets
    from mvbench.video import write_video
    from mvbench.triangulation import read_triangulation, stack_cameras, triangulate

    from mvbench._outputs import check_output

    wanted = np.array(_frames(frames), dtype=np.int64)
    if not 0.0 <= conf_gate <= 1.0:
        raise InputError(None, f"--conf-gate must be a confidence in [0, 1], got {conf_gate:g}")
    check_output(out, "--out", "dir", inputs=[recording])
    settings = settings_for(recording)
    source = from_settings(source, "source", settings, "sapiens")
    session, recs = resolve_recordings(recording)
    if session.subject_rule is None:
        session.subject_rule = from_settings(None, "subject", settings)
    if len(recs) != 1 or (recording / "session.toml").exists():
        raise InputError(recording, "give one recording folder, not a session")
    rec = recs[0]
    rig = session.rig()
    kpsets = {cam: rec.load(source, cam) for cam in session.cameras}
    others = None
    tri_path = rec.path / "triangulated" / f"{source}.npz"
    if needs_association(list(kpsets.values())):
        fidx = np.unique(np.concatenate([kp.frame_index for kp in kpsets.values()]))
        slots = _stored_slots(tri_path, fidx)
        sets = [on_frames(kp, fidx) for kp in kpsets.values()]
        if slots is None:
            _, ident = subject_sets(rig, sets, fidx, session.fps, parse_subject(session.subject_rule), where=rec.id)
            slots = ident.subject_slot
        people = stack_people(sets, fidx)  # [C, T, P, J, 3]
        others = _others(people, slots)
        kpsets = {cam: kp.select_people(slots[c]) for c, (cam, kp) in enumerate(zip(kpsets, sets))}
    kp2d, fidx, layout = stack_cameras(kpsets, lambda n: rec.keypoint_path(source, n))
    missing = [int(f) for f in wanted if f not in set(fidx.tolist())]
    if missing:
        raise InputError(rec.keypoint_path(source, session.cameras[0]).parent,
                         f"frame(s) {', '.join(map(str, missing))} not in the {source} keypoints")
    sel = np.searchsorted(fidx, wanted)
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
    others = None if others is None else others[:, sel]
    if model is not None:
        from mvbench.evaluate.harness import resolve_models
        from mvbench.layouts import convert
        from mvbench.people import match_subject

        (_, src), = resolve_models([model])
        drawn = np.full(drawn.shape, np.nan)
        others = None
        with np.errstate(all="ignore"):
            rep = rig.project(points)  # [C, T, J, 2]
        for c, cam in enumerate(session.cameras):
            pred = src.predict(rec, cam, wanted)
            if pred is None:
                continue
            if pred.keypoints_3d is not None and not np.any(pred.keypoints[..., 2] > 0):
                pred = _projection_drawn(pred)  # a 3D model's 2D is its projection, with no confidence
            placed = on_frames(pred, wanted)
            people = convert(placed.people(), pred.layout, layout)  # [T, P, J, 3]
            slot, _ = match_subject(people, rep[c], tuple(rig.cameras[c].size))
            drawn[c] = np.where((slot >= 0)[:, None, None], people[np.arange(len(wanted)), np.maximum(slot, 0)], np.nan)
            if people.shape[1] > 1:
                others = np.full((len(session.cameras), len(wanted), people.shape[1] - 1) + people.shape[2:], np.nan) \
                    if others is None or others.shape[2] < people.shape[1] - 1 else others
                others[c, :, :people.shape[1] - 1] = _others(people[None], slot[None])[0]
        _check_drawn(model, src, rec, session.cameras, drawn, wanted, conf_gate)
    stem = rec.id.replace("/", "_")
    if mp4:
        check_output(out / f"{stem}_frames{int(wanted[0])}-{int(wanted[-1])}.mp4", "--mp4", "file")
    out.mkdir(parents=True, exist_ok=True)
    _atomic.remove_stale(out, recursive=False)  # temporaries a killed overlay left (their writers are gone)

    def frame_image(t: int, f: int) -> np.ndarray:
        backgrounds = [read_video_frame(rec.video_path(cam), int(f)) if rec.video_path(cam).exists() else None
                       for cam in session.cameras]
        return overlay_frame(rig, drawn[:, t], points[t], backgrounds, conf_gate, tile_width=tile_width,
                             others=None if others is None else others[:, t], bones=get_layout(layout).bone_indices,
                             detection_name=model or source)

    if mp4:
        path = out / f"{stem}_frames{int(wanted[0])}-{int(wanted[-1])}.mp4"

        def images(step):
            for t, f in enumerate(wanted):
                yield frame_image(t, f)
                step(f"frame {int(f)}")

        with steps("overlay", len(wanted)) as step:
            write_video(path, images(step), fps, codec="h264")  # plays in browsers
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
