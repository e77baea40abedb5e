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

import contextlib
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
        raise InputError(
            None, f"--frames must be comma-separated frame numbers or ranges A-B, got {text!r}"
        ) from None
    if not frames or min(frames) < 0:
        raise InputError(None, f"--frames must be non-negative frame numbers, got {text!r}")
    return list(dict.fromkeys(frames))  # in the order given, each once


class _StepLines:
    """A :class:`mvbench.progress.Progress` drawn by :func:`mvbench.cli._progress.steps`: a bar on a
    terminal, else a line per step on stderr (``overlay: 3/8 frame 120``)."""

    @contextlib.contextmanager
    def task(self, description: str, total: int, *, completed: int = 0):
        from mvbench.cli._progress import steps

        with steps(description, total) as step:
            yield _Step(step)


class _Step:
    def __init__(self, step) -> None:
        self._step = step

    def advance(self, n: int = 1, *, note: str = "") -> None:
        for _ in range(n):
            self._step(note)


@app.command()
def overlay(
    recording: Path = typer.Argument(..., help="a recording folder inside a session"),
    source: str = typer.Option(
        None,
        "--source",
        help="keypoint source of the reference [default: mvbench.toml's source, else sapiens]",
    ),
    model: str = typer.Option(
        None, "--model", metavar="SPEC", help=f"draw this model's 2D against the reference; {MODEL_SPEC_HELP}"
    ),
    frames: str = typer.Option(..., "--frames", help="frame numbers, comma-separated (e.g. 0,120,300)"),
    out: Path = typer.Option(..., "--out", help="output folder for the PNGs"),
    tile_width: int = typer.Option(960, "--tile-width", min=64, help="width of each camera's tile, px"),
    conf_gate: float = typer.Option(0.5, "--conf-gate", help="detections below this are not drawn"),
    mp4: bool = typer.Option(False, "--mp4", help="write the frames as one MP4 instead of one PNG each"),
    fps: float = typer.Option(10.0, "--fps", min=0.1, help="frame rate of the --mp4 video"),
) -> None:
    """Draw detections, the reprojected 3D reference and their residuals per camera, one tiled PNG per frame."""
    from mvbench._outputs import check_output
    from mvbench.cli._defaults import from_settings, settings_for
    from mvbench.errors import InputError
    from mvbench.overlay_recording import overlay_recording, video_path, write_overlays

    wanted = _frames(frames)
    if not 0.0 <= conf_gate <= 1.0:
        raise InputError(None, f"--conf-gate must be a confidence in [0, 1], got {conf_gate:g}")
    check_output(out, "--out", "dir", inputs=[recording])
    settings = settings_for(recording)
    source = from_settings(source, "source", settings, "sapiens")
    view = overlay_recording(
        recording,
        wanted,
        source,
        model,
        conf_gate,
        from_settings(None, "subject", settings),
        warn=lambda line: typer.echo(line, err=True),
    )
    cameras = len(view.recording.session.cameras)
    if mp4:
        check_output(video_path(view, out), "--mp4", "file")
        (path,) = write_overlays(view, out, conf_gate, tile_width, fps=fps, progress=_StepLines())
        typer.echo(f"{path} ({len(wanted)} frames at {fps:g} fps, {cameras} cameras; reference: {view.how})")
        return
    for path in write_overlays(view, out, conf_gate, tile_width):
        typer.echo(f"{path} ({cameras} cameras; reference: {view.how})")
