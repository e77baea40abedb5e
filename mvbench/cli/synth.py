"""``mvbench synth COHORT``: write a synthetic infant cohort with ground truth."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app

DEFAULT_BOARD = "charuco:7x5:109:87.2:DICT_6X6_250"


@app.command()
def synth(
    cohort: Path = typer.Argument(..., help="cohort directory to create"),
    subjects: int = typer.Option(6, "--subjects", help="held-out infants (multi-camera rig)"),
    train_subjects: int = typer.Option(8, "--train-subjects", help="training infants (one camera each)"),
    sessions: int = typer.Option(1, "--sessions", help="sessions per infant"),
    recordings: int = typer.Option(2, "--recordings", help="recordings per session"),
    frames: int = typer.Option(600, "--frames", help="frames per recording (30 fps)"),
    cameras: int = typer.Option(8, "--cameras", help="cameras in the held-out rig"),
    seed: int = typer.Option(0, "--seed", help="random seed (same seed, same cohort)"),
    noise_px: float = typer.Option(2.0, "--noise-px", help="Sapiens-like pixel noise std"),
    outlier_rate: float = typer.Option(0.04, "--outlier-rate", help="fraction of gross outliers"),
    drop_rate: float = typer.Option(0.03, "--drop-rate", help="fraction of dropped detections"),
    board_videos: bool = typer.Option(
        True, "--board-videos/--no-board-videos", help="render calibration board videos per held-out session"
    ),
    board: str = typer.Option(DEFAULT_BOARD, "--board", help="board SPEC for the calibration videos"),
    board_frames: int = typer.Option(120, "--board-frames", min=2, help="frames per board video (≥ 2)"),
    keypoint_form: str = typer.Option(
        "packed",
        "--keypoint-form",
        help="packed (~5 bytes per 2D keypoint, ≤ 0.0078 px) or plain (np.savez, exact)",
    ),
    caregiver: float = typer.Option(
        0.0,
        "--caregiver",
        metavar="RATE",
        help="share of held-out recordings with a caregiver in view (0–1; each "
        "recording's own draw decides): both people in the detections",
    ),
    force: bool = typer.Option(False, "--force", help="overwrite a non-empty directory"),
    videos: bool = typer.Option(
        False,
        "--videos",
        help="render videos/<camera>.mp4 of every recording "
        "(the shaded infant on its mat, and the caregiver; "
        "for mvbench predict)",
    ),
) -> None:
    """Write a synthetic cohort: infants on a mat, a camera rig, Sapiens-like 2D, simulated models,
    ground truth (with --caregiver, an adult beside the mat in some held-out recordings)."""
    from mvbench._text import count
    from mvbench.cli._progress import steps
    from mvbench.errors import InputError
    from mvbench.synth import (
        SynthConfig,
        caregiver_recordings,
        count_recordings,
        plan_sessions,
        session_rig,
        write_cohort,
    )

    from mvbench._outputs import check_output

    check_output(cohort, "COHORT", "dir")
    if cohort.is_dir() and any(cohort.iterdir()) and not force:
        raise InputError(cohort, "directory is not empty (use --force to overwrite)")

    config = SynthConfig(
        subjects=subjects,
        train_subjects=train_subjects,
        sessions_per_subject=sessions,
        recordings_per_session=recordings,
        frames=frames,
        cameras=cameras,
        seed=seed,
        noise_px=noise_px,
        outlier_rate=outlier_rate,
        drop_rate=drop_rate,
        keypoint_form=keypoint_form,
        caregiver=caregiver,
    )
    # a bar on a terminal, a line per recording when logged (a long run shows where it is)
    with steps("synth", count_recordings(config)) as step:
        c = write_cohort(cohort, config, overwrite=force, on_recording=step)
    if board_videos:
        render = _board_renderer()
        heldout = [p for p in plan_sessions(config) if p.role == "heldout"]
        if render is None:
            typer.echo(
                "warning: board videos skipped: calib.synthetic.render_board_videos is not available",
                err=True,
            )
        elif heldout:
            with steps("board videos", len(heldout)) as step:
                for i, plan in enumerate(heldout):
                    out_dir = Path(cohort) / plan.subject / plan.session / "calibration"
                    render(
                        session_rig(config, plan), board, out_dir, n_frames=board_frames, seed=seed * 1000 + i
                    )
                    step(f"{plan.subject}/{plan.session}")
    if videos:
        from mvbench.synth.video import render_cohort_videos

        with steps("videos", count_recordings(config)) as step:
            render_cohort_videos(cohort, on_recording=step)
    with_caregiver = f", {len(caregiver_recordings(config))} with a caregiver" if config.caregiver > 0 else ""
    typer.echo(
        f"{cohort}: {count(len(c.subjects), 'subject')}, {count(len(c.sessions), 'session')}, "
        f"{count(len(c.recordings), 'recording')}{with_caregiver}"
    )


def _board_renderer():
    """``render(rig, board, out_dir, n_frames=, seed=)``: ``calib.synthetic.render_board_videos`` at
    its default encoding, if that module exists yet, else None."""
    try:
        from calib.synthetic import BoardRendering, render_board_videos
    except ImportError:
        return None

    def render(rig, board, out_dir, n_frames, seed):
        return render_board_videos(rig, board, out_dir, BoardRendering(n_frames=n_frames), seed=seed)

    return render
