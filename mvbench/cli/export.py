"""``mvbench export RECORDING --source NAME --format trc|c3d|csv --out FILE``."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app


@app.command()
def export(
    recording: Path = typer.Argument(..., help="a recording folder (COHORT/<subject>/<session>/<recording>)"),
    source: str = typer.Option(
        None,
        "--source",
        help="the keypoint source whose triangulation to export "
        "[default: mvbench.toml's source; required without it]",
    ),
    fmt: str = typer.Option(
        "trc", "--format", help="trc (OpenSim, Pose2Sim) | c3d (Visual3D, ezc3d) | csv (anipose)"
    ),
    out: Path = typer.Option(..., "--out", help="output file"),
    up: str = typer.Option(
        "z",
        "--up",
        help="z: the rig's world frame; y: Y-up, (X,Y,Z) = (y,z,x) of the world, "
        "as Pose2Sim/OpenSim expect (not for csv)",
    ),
    units: str = typer.Option(None, "--units", help="m | cm | mm (default m for trc, mm for c3d; csv is mm)"),
    triangulation: Path = typer.Option(
        None, "--triangulation", help="a triangulation file other than <recording>/triangulated/<source>.npz"
    ),
    keep_empty: bool = typer.Option(False, "--keep-empty", help="also write keypoints never triangulated"),
) -> None:
    """Write a recording's triangulated 3D keypoints for OpenSim (TRC), Visual3D (C3D) or anipose (CSV)."""
    from mvbench._outputs import check_output
    from mvbench.cli._defaults import from_settings, settings_for
    from mvbench.cohort import resolve_recordings
    from mvbench.errors import InputError
    from mvbench.interop.export import export_recording, triangulation_path

    source = from_settings(source, "source", settings_for(recording))
    if source is None:
        raise InputError(None, "give --source NAME (or set source or reference in the cohort's mvbench.toml)")

    session, recs = resolve_recordings(recording)
    if len(recs) != 1:
        raise InputError(recording, "is a session: give one recording folder")
    if fmt == "csv" and up != "z":
        raise InputError(None, "--up applies to trc and c3d; the anipose CSV is in the rig's world frame")
    if fmt == "csv" and units not in (None, "mm"):
        raise InputError(None, "the anipose CSV is in the calibration's units (mm)")
    # before any work: --out naming the triangulation it reads (or the calibration) would destroy it
    check_output(
        out,
        "--out",
        "file",
        inputs=[triangulation_path(recs[0].path, source, triangulation), session.calibration_path],
    )
    res = export_recording(
        recs[0], source, fmt, out, up=up, units=units, triangulation=triangulation, keep_empty=keep_empty
    )
    dropped = f"; {len(res['dropped'])} keypoints never triangulated left out" if res["dropped"] else ""
    typer.echo(f"{res['triangulation']} → {out}: {res['frames']} frames × {res['markers']} markers{dropped}")
