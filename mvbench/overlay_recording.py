"""One recording's overlays: what ``mvbench overlay`` draws for chosen frames, and the files it writes.

The reference is ``<recording>/triangulated/<source>.npz`` when it holds every chosen frame, else
the source's 2D triangulated on the spot with the published method. The detections drawn are the
source's, or a model's 2D (its residuals against the reference). With several people per camera
the subject's detections are drawn against the reference and the other people as crosses: the
subject as the triangulation file's identity decisions have it (else associated now), a model's
person as evaluate matches it to the subject (:func:`mvbench.evaluate.identity.subject_projection`,
:func:`mvbench.people.match_subject` over :func:`mvbench.people.match_joints`), its frames placed
on the chosen ones as evaluate places them (:func:`mvbench.evaluate.sampling.stack_cameras`). A
model of 3D (``trc:``) is drawn as its projection into each camera. The drawing is
:func:`mvbench.overlay.overlay_frame`'s.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from jaxtyping import Float, Int

from mvbench.errors import InputError
from mvbench.progress import SILENT, Progress


def _warn(line: str) -> None:
    print(line, file=sys.stderr)


@dataclasses.dataclass(frozen=True)
class RecordingOverlay:
    """The arrays of one recording's overlays on the chosen frames.

    Attributes:
        recording: the :class:`~mvbench.cohort.Recording`; rig: its session's rig.
        frames: ``[T]`` the chosen frame numbers, in the order given.
        drawn: ``[C, T, J, 3]`` the detections drawn (x px, y px, confidence; NaN: none), in ``layout``.
        points: ``[T, J, 3]`` the 3D reference, world mm (NaN: none).
        others: ``[C, T, K, J, 3]`` the other people's detections, or None with one person per camera.
        layout: the reference source's layout.
        how: where the reference came from (for the log).
        detection_name: the source or model whose detections are drawn (for the legend).
    """

    recording: object
    rig: object
    frames: Int[np.ndarray, " frames"]
    drawn: Float[np.ndarray, "cams frames joints 3"]
    points: Float[np.ndarray, "frames joints 3"]
    others: np.ndarray | None
    layout: str
    how: str
    detection_name: str

    def image(self, t: int, conf_gate: float = 0.5, tile_width: int = 960) -> np.ndarray:
        """``[H, W, 3]`` uint8 BGR: the tiled overlay of the ``t``-th chosen frame over its videos' frames."""
        from mvbench.layouts import get_layout
        from mvbench.overlay import OverlayStyle, overlay_frame
        from mvbench.video import read_frame

        f, rec = int(self.frames[t]), self.recording
        backgrounds = [
            read_frame(rec.video_path(cam), f) if rec.video_path(cam).exists() else None
            for cam in rec.session.cameras
        ]
        style = OverlayStyle(
            conf_gate,
            tile_width,
            bones=get_layout(self.layout).bone_indices,
            detection_name=self.detection_name,
        )
        return overlay_frame(
            self.rig,
            self.drawn[:, t],
            self.points[t],
            backgrounds,
            style,
            others=None if self.others is None else self.others[:, t],
        )


def overlay_recording(
    recording: str | Path,
    frames: Sequence[int],
    source: str,
    model: str | None = None,
    conf_gate: float = 0.5,
    subject: str | None = None,
    warn: Callable[[str], None] = _warn,
) -> RecordingOverlay:
    """What the overlays of ``recording`` on ``frames`` draw (module docstring).

    Args:
        recording: a recording folder inside a session.
        frames: frame numbers (each in the source's keypoints).
        source: the keypoint source of the reference.
        model: a model spec (:func:`mvbench.evaluate.harness.resolve_models`) whose 2D is drawn
            instead of the source's.
        conf_gate: detections below it are not drawn (and a model drawing none is an error).
        subject: the subject rule where the session's ``session.toml`` names none.
        warn: receives the line naming the cameras where ``model`` draws nothing.

    Raises:
        InputError: not one recording; a frame the source lacks; a model that draws nothing in
            any camera.
    """
    from mvbench.cohort import resolve_recordings
    from mvbench.people import needs_association, on_frames, parse_subject, stack_people, subject_sets
    from mvbench.triangulation import read_triangulation, stack_cameras, triangulate

    recording, wanted = Path(recording), np.asarray(frames, dtype=np.int64)
    session, recs = resolve_recordings(recording)
    if session.subject_rule is None:
        session.subject_rule = subject
    if len(recs) != 1 or (recording / "session.toml").exists():
        raise InputError(recording, "give one recording folder, not a session")
    rec = recs[0]
    rig = session.rig()
    kpsets = {cam: rec.load(source, cam) for cam in session.cameras}
    others = None
    tri_path = rec.path / "triangulated" / f"{source}.npz"
    stored, unreadable = None, None  # the triangulation file, read once (its error raised where it is used)
    if tri_path.exists():
        try:
            stored = read_triangulation(tri_path)
        except InputError as exc:
            unreadable = exc
    if needs_association(list(kpsets.values())):
        fidx = np.unique(np.concatenate([kp.frame_index for kp in kpsets.values()]))
        slots = _stored_slots(None if stored is None else stored[1], fidx)
        sets = [on_frames(kp, fidx) for kp in kpsets.values()]
        if slots is None:
            _, ident = subject_sets(
                rig, sets, fidx, session.fps, parse_subject(session.subject_rule), where=rec.id
            )
            slots = ident.subject_slot
        others = _others(stack_people(sets, fidx), slots)  # [C, T, P - 1, J, 3]
        kpsets = {cam: kp.select_people(slots[c]) for c, (cam, kp) in enumerate(zip(kpsets, sets))}
    kp2d, fidx, layout = stack_cameras(kpsets, lambda n: rec.keypoint_path(source, n))
    have = set(fidx.tolist())
    missing = [int(f) for f in wanted if f not in have]
    if missing:
        raise InputError(
            rec.keypoint_path(source, session.cameras[0]).parent,
            f"frame(s) {', '.join(map(str, missing))} not in the {source} keypoints",
        )
    sel = np.searchsorted(fidx, wanted)
    points = None
    if unreadable is not None:
        raise unreadable
    if stored is not None:
        tri, meta = stored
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
        drawn, others = _model_drawn(model, rec, rig, wanted, points, layout, conf_gate, warn)
    return RecordingOverlay(rec, rig, wanted, drawn, points, others, layout, how, model or source)


def video_path(overlay: RecordingOverlay, out: str | Path) -> Path:
    """Where :func:`write_overlays` puts the video of ``overlay`` in ``out``."""
    frames = overlay.frames
    return (
        Path(out) / f"{overlay.recording.id.replace('/', '_')}_frames{int(frames[0])}-{int(frames[-1])}.mp4"
    )


def write_overlays(
    overlay: RecordingOverlay,
    out: str | Path,
    conf_gate: float = 0.5,
    tile_width: int = 960,
    fps: float | None = None,
    progress: Progress = SILENT,
) -> list[Path]:
    """Write ``overlay``'s images into ``out`` (created): one PNG per frame
    (``<recording id>_frame<N>.png``, ``/`` → ``_``), or with ``fps`` one H.264 video of the frames
    in order (``<recording id>_frames<first>-<last>.mp4``; ``progress`` gets a task ``overlay`` of a
    step per frame, noted ``frame N``). Temporaries a killed run left in ``out`` are removed first.

    Returns:
        The paths written.
    """
    import cv2

    from mvbench import _atomic
    from mvbench.video import write_video

    out, frames = Path(out), overlay.frames
    stem = overlay.recording.id.replace("/", "_")
    out.mkdir(parents=True, exist_ok=True)
    _atomic.remove_stale(out, recursive=False)  # temporaries a killed overlay left (their writers are gone)
    if fps is not None:
        path = video_path(overlay, out)

        def images(task):
            for t, f in enumerate(frames):
                yield overlay.image(t, conf_gate, tile_width)
                task.advance(note=f"frame {int(f)}")

        with progress.task("overlay", total=len(frames)) as task:
            write_video(path, images(task), fps, codec="h264")  # plays in browsers
        return [path]
    paths = []
    for t, f in enumerate(frames):
        ok, buf = cv2.imencode(".png", overlay.image(t, conf_gate, tile_width))
        if not ok:
            raise InputError(out, "PNG encoding failed")
        paths.append(out / f"{stem}_frame{int(f)}.png")
        _atomic.write_bytes(paths[-1], buf.tobytes())
    return paths


def _model_drawn(
    model: str,
    rec,
    rig,
    wanted: np.ndarray,
    points: np.ndarray,
    layout: str,
    conf_gate: float,
    warn: Callable[[str], None],
) -> tuple[np.ndarray, np.ndarray | None]:
    """``(drawn [C, T, J, 3], others [C, T, K, J, 3] | None)`` of ``model`` on ``wanted``, in
    ``layout``: per camera the person evaluate matches to the subject's reference ``points``."""
    from mvbench.evaluate.harness import resolve_models
    from mvbench.evaluate.identity import subject_projection
    from mvbench.evaluate.reference import Reference
    from mvbench.evaluate.sampling import stack_cameras
    from mvbench.layouts import convert
    from mvbench.people import match_joints, match_subject, on_frames

    ((_, src),) = resolve_models([model])
    cameras = rec.session.cameras
    order = np.argsort(wanted, kind="stable")  # evaluate's frame grids are sorted; --frames keeps its order
    grid, back = wanted[order], np.argsort(order)
    ref = Reference(
        key="",
        frame_index=grid,
        layout=layout,
        points=points[order],
        problems=[],
        confidence=np.full(points.shape[:2], np.nan),
        n_cameras=np.zeros(points.shape[:2], np.int64),
    )
    subject, rest, model_layout = [], [None] * len(cameras), layout
    for c, cam in enumerate(cameras):
        pred = src.predict(rec, cam, grid)
        if pred is None:
            subject.append(None)
            continue
        if pred.keypoints_3d is not None and not np.any(pred.keypoints[..., 2] > 0):
            pred = _projection_drawn(pred)  # a 3D model's 2D is its projection, with no confidence
        placed, model_layout = on_frames(pred, grid), pred.layout
        people = placed.people()  # [T, P, Jm, 3]
        slot, _ = match_subject(
            people,
            subject_projection(rig, ref, c, pred.layout),
            tuple(rig.cameras[c].size),
            joints=match_joints(pred.layout),
        )
        subject.append(placed.select_people(slot))
        if people.shape[1] > 1:
            rest[c] = _others(people[None], slot[None])[0]
    drawn = convert(stack_cameras(subject, grid, model_layout)[0], model_layout, layout)[:, back]
    others = None
    if any(r is not None for r in rest):
        K = max(r.shape[1] for r in rest if r is not None)
        others = np.full((len(cameras), len(wanted), K) + drawn.shape[2:], np.nan)
        for c, r in enumerate(rest):
            if r is not None:
                others[c, :, : r.shape[1]] = convert(r, model_layout, layout)[back]
    _check_drawn(model, src, rec, cameras, drawn, wanted, conf_gate, warn)
    return drawn, others


def _stored_slots(meta: dict | None, frames):
    """The subject's slots ``[C, T]`` on ``frames`` from a triangulation file's identity decisions
    (its ``meta``; None when there is no file, it has none, or not for all of these frames)."""
    if meta is None or "subject_slot" not in meta:
        return None
    have = np.asarray(meta["identity_frame_index"])
    pos = np.clip(np.searchsorted(have, frames), 0, max(len(have) - 1, 0))
    if not len(have) or not np.all(have[pos] == frames):
        return None
    return np.asarray(meta["subject_slot"], dtype=np.int64)[:, pos]


def _others(people, slots):
    """``[C, T, P - 1, J, 3]``: every person of ``people [C, T, P, J, 3]`` but the subject's slot
    (``slots [C, T]``, −1: all of them but the last slot, which is then empty)."""
    C, T, P = people.shape[:3]
    keep = np.ones((C, T, P), bool)
    c, t = np.nonzero(slots >= 0)
    keep[c, t, slots[c, t]] = False
    order = np.argsort(~keep, axis=-1, kind="stable")[..., : P - 1]  # the kept slots first
    out = np.take_along_axis(people, order[..., None, None], axis=2)
    dropped = np.take_along_axis(~keep, order, axis=-1)
    out[dropped] = np.nan
    return out


def _projection_drawn(pred):
    """A 3D model's keypoint set with its projections drawn: confidence 1 where a point projects."""
    kp = np.array(pred.keypoints, dtype=np.float32)
    kp[..., 2] = np.where(np.isfinite(kp[..., :2]).all(-1), 1.0, 0.0)
    return dataclasses.replace(pred, keypoints=kp)


def _check_drawn(model: str, src, rec, cameras: list[str], drawn, wanted, conf_gate: float, warn) -> None:
    """An error naming ``model`` (and where it looked) when it draws nothing in any camera; a
    warning naming the cameras where it draws nothing when others have something."""
    has = (np.isfinite(drawn).all(-1) & (drawn[..., 2] >= conf_gate)).any(axis=(1, 2))  # [C]
    frames = ", ".join(str(int(f)) for f in wanted[:6]) + ("…" if len(wanted) > 6 else "")
    if not has.any():
        where = src.searched(rec) if callable(getattr(src, "searched", None)) else rec.path
        raise InputError(
            None,
            f"--model {model} draws nothing in {rec.id} at frame(s) {frames}: no output in any "
            f"camera at or above --conf-gate {conf_gate:g} (looked in {where})",
        )
    if not has.all():
        empty = [c for c, h in zip(cameras, has) if not h]
        warn(f"warning: --model {model} draws nothing in camera(s) {', '.join(empty)} at frame(s) {frames}")
