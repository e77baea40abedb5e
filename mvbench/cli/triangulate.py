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
from mvbench.triangulation import MAX_GAP_S, TriangulationParams


def _format_diagnostics(diag) -> list[str]:
    """The printed per-camera table."""
    lines = [
        "  camera        used  gated  mean px  median px  bias x  bias y  loo bias  mean w  down-w  σ_px"
    ]
    for name, _n_det, n_gated, n_used, mean, med, bx, by, _mb, loo, _rest, mw, down, sig in diag.rows():
        lines.append(
            f"  {name:<12} {n_used:>5} {n_gated:>6} {mean:>8.2f} {med:>10.2f} {bx:>7.2f} {by:>7.2f} "
            f"{loo:>9.2f} {mw:>7.2f} {down:>7.1%} {sig:>5.1f}"
        )
    return lines


@app.command()
def triangulate(
    target: Path = typer.Argument(..., help="a session folder (all its recordings) or one recording folder"),
    source: str = typer.Option(
        None, "--source", help="keypoint source to triangulate [default: mvbench.toml's source, else sapiens]"
    ),
    method: str = typer.Option(TriangulationParams.method, "--method", help="robust | dlt"),
    sigma_mm: float = typer.Option(
        TriangulationParams.sigma_mm, "--sigma-mm", help="σ of the robust pair weighting, mm"
    ),
    conf_gate: float = typer.Option(
        TriangulationParams.conf_gate, "--conf-gate", help="detections with lower confidence are removed"
    ),
    refine: bool = typer.Option(
        TriangulationParams.refine,
        "--refine",
        help="opt in to the pixel refinement after the published method",
    ),
    sigma_px: float = typer.Option(
        TriangulationParams.sigma_px,
        "--sigma-px",
        help="fixed σ of the pixel refinement, px (default: adaptive per camera)",
    ),
    refine_iters: int = typer.Option(
        TriangulationParams.refine_iters, "--refine-iters", min=1, help="pixel refinement rounds"
    ),
    solve: str = typer.Option(
        TriangulationParams.solve, "--solve", help="homogeneous (the published DLT) | inhomogeneous"
    ),
    stride: int = typer.Option(1, "--stride", min=1, help="keep frames with frame_index % stride == 0"),
    force: bool = typer.Option(False, "--force", help="replace a triangulation made with other settings"),
    temporal: float = typer.Option(
        None,
        "--temporal",
        help="optional (never the published protocol): robust "
        "temporal smoothing and gap filling, cutoff in Hz",
    ),
    max_gap_s: float = typer.Option(MAX_GAP_S, "--max-gap-s", help="with --temporal: longest gap filled, s"),
    subject: str = typer.Option(
        None,
        "--subject",
        help="with several people per camera: smallest (the infant; "
        "default) | largest | track:N | point:X,Y,Z (world mm); "
        "default: the session's [people] subject, else "
        "mvbench.toml's subject",
    ),
    wait: bool = typer.Option(
        False,
        "--wait",
        help="when another run is triangulating this session, wait for it (default: exit 2 naming it)",
    ),
) -> None:
    """Triangulate a source's 2D keypoints across the rig into <recording>/triangulated/<source>.npz
    (the published robust method by default) and report each camera's agreement with the result."""
    from mvbench.cli._defaults import from_settings, settings_for
    from mvbench.cli._kernels import announce_compile
    from mvbench.triangulation import SessionOptions, triangulate_recordings

    defaults = settings_for(target)
    source = from_settings(source, "source", defaults, "sapiens")
    params = TriangulationParams(
        method=method,
        sigma_mm=sigma_mm,
        conf_gate=conf_gate,
        refine=refine,
        sigma_px=sigma_px,
        refine_iters=refine_iters,
        solve=solve,
    )
    cold = []  # whether the kernels had to be compiled, once they start loading

    def compiled(seconds: float) -> None:
        if cold[0]:
            typer.echo(f"kernels compiled in {seconds:.1f} s (not in the rates below)", err=True)

    options = SessionOptions(
        stride=stride,
        temporal_hz=temporal,
        max_gap_s=max_gap_s,
        subject=subject,
        default_subject=lambda: from_settings(None, "subject", defaults),
        force=force,
        wait=wait,
    )
    triangulate_recordings(
        target,
        source,
        params,
        options,
        on_ready=compiled,
        on_recording=_report,
        on_start=lambda: cold.append(announce_compile(["triangulation"])),
    )


def _report(done) -> None:
    """What the command prints of one recording (a :class:`~mvbench.triangulation.RecordingTriangulation`)."""
    typer.echo(done.summary)
    for line in _format_diagnostics(done.diagnostics):
        typer.echo(line)
    for _, line in done.diagnostics.bias_warnings():
        typer.echo(f"  {line}")
    typer.echo(f"  per-camera table → {done.cameras_csv}")
    if done.identity is not None:
        typer.echo(f"  several people: {done.identity.describe()}; tracks → {done.tracks_csv}")
        for w in done.identity.warnings:
            typer.echo(f"warning: {w}", err=True)
