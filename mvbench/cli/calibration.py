"""``mvbench calibration compare A B [--recording R]``: two calibrations of one rig side by side."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app

calibration_app = typer.Typer(help="Look at calibrations: compare two of one rig.", no_args_is_help=True)
app.add_typer(calibration_app, name="calibration")

_COLUMNS = [  # (column, header, format)
    ("camera", "camera", "{}"),
    ("fx_a", "fx A", "{:.1f}"),
    ("fx_b", "fx B", "{:.1f}"),
    ("focal_diff_pct", "focal Δ %", "{:+.2f}"),
    ("cx_a", "cx A", "{:.1f}"),
    ("cy_a", "cy A", "{:.1f}"),
    ("cx_b", "cx B", "{:.1f}"),
    ("cy_b", "cy B", "{:.1f}"),
    ("pp_diff_px", "pp Δ px", "{:.1f}"),
    ("lens_a_max_px", "lens A px", "{:.2f}"),
    ("lens_b_max_px", "lens B px", "{:.2f}"),
    ("lens_diff_max_px", "lens Δ max px", "{:.2f}"),
    ("lens_diff_rms_px", "lens Δ rms px", "{:.2f}"),
    ("rotation_deg", "rotation °", "{:.3f}"),
    ("centre_mm", "centre mm", "{:.1f}"),
    ("reproj_a_px", "reproj A px", "{:.2f}"),
    ("reproj_b_px", "reproj B px", "{:.2f}"),
]


def format_table(table) -> str:
    """The comparison as aligned text columns (NaN shown as "—")."""
    import math

    cols = [(c, h, f) for c, h, f in _COLUMNS if c in table.columns]
    cells = [[h for _, h, _ in cols]]
    for _, row in table.iterrows():
        cells.append(
            [
                ("—" if isinstance(row[c], float) and math.isnan(row[c]) else f.format(row[c]))
                for c, _, f in cols
            ]
        )
    widths = [max(len(r[i]) for r in cells) for i in range(len(cols))]
    return "\n".join(
        "  ".join(v.rjust(w) if i else v.ljust(w) for i, (v, w) in enumerate(zip(r, widths))) for r in cells
    )


def _recording_keypoints(recording: Path, source: str | None, names: list[str]):
    """``[C, T, J, 3]`` 2D keypoints of ``recording`` for the calibration cameras ``names`` (matched
    to the session's cameras by name, number or order), and the source used."""
    import numpy as np

    from mvbench.cohort import resolve_recordings
    from mvbench.errors import InputError
    from mvbench.interop.matching import match_cameras
    from mvbench.triangulation import stack_cameras

    session, recs = resolve_recordings(recording)
    if len(recs) != 1:
        raise InputError(recording, f"--recording must name one recording, not a session of {len(recs)}")
    rec = recs[0]
    sources = rec.sources()
    if source is None:
        if len(sources) != 1:
            raise InputError(
                rec.path, f"holds the sources {', '.join(sources) or '(none)'}; choose one with --source"
            )
        source = sources[0]
    elif source not in sources:
        raise InputError(rec.path, f"has no keypoints/{source}/ (sources: {', '.join(sources) or 'none'})")
    mapping, _ = match_cameras(session.cameras, names, where=rec.path)
    by_cal = {v: k for k, v in mapping.items()}
    missing = [n for n in names if n not in by_cal]
    if missing:
        raise InputError(rec.path, f"has no camera for calibration camera(s) {', '.join(missing)}")
    sets = {n: rec.load(source, by_cal[n]) for n in names}
    if any(np.asarray(kp.keypoints).ndim == 4 for kp in sets.values()):
        raise InputError(
            rec.path, f"{source} holds several people per frame; compare on a source of one person"
        )
    kp2d, _, _ = stack_cameras(sets, lambda n: rec.keypoint_path(source, by_cal[n]))
    return kp2d, source


@calibration_app.command("compare")
def compare(
    first: Path = typer.Argument(..., help="a calibration file (any format mvbench reads)"),
    second: Path = typer.Argument(..., help="another calibration of the same cameras"),
    recording: Path = typer.Option(
        None,
        "--recording",
        help="a cohort recording: the reprojection error each calibration leaves on its 2D keypoints",
    ),
    source: str = typer.Option(
        None, "--source", help="the recording's keypoint source (default: its only one)"
    ),
    out: Path = typer.Option(None, "--out", help="folder for comparison.csv and the figures"),
) -> None:
    """Two calibrations of one rig side by side, per camera: focal length and principal point, the
    distortion as the image displacement it causes across the field, the pose after the best
    similarity alignment of the rigs, and (with --recording) the reprojection error on real 2D."""
    import numpy as np

    from calib.compare import compare_calibrations, reprojection_by_camera
    from mvbench.calibfiles import DESCRIPTIONS, detect_format, read_rig
    from mvbench.camera import Rig

    rig_a, rig_b = read_rig(first), read_rig(second)
    cmp = compare_calibrations(rig_a, rig_b)
    typer.echo(f"A: {first} ({DESCRIPTIONS[detect_format(first)]}, {len(rig_a)} cameras)")
    typer.echo(f"B: {second} ({DESCRIPTIONS[detect_format(second)]}, {len(rig_b)} cameras)")
    if recording is not None:
        a = rig_a.subset([p for p, _ in cmp.pairs])
        b = Rig([rig_b[q].replace(name=p) for p, q in cmp.pairs])
        kp2d, used = _recording_keypoints(recording, source, a.names)
        for label, rig in (("a", a), ("b", b)):
            mean, _, n = reprojection_by_camera(rig, kp2d)
            cmp.table[f"reproj_{label}_px"] = mean
        typer.echo(
            f"reprojection: {used} 2D of {recording} ({int(n.sum())} detections with confidence > 0.5), "
            "triangulated with each calibration (robust method)"
        )
    typer.echo(format_table(cmp.table))
    if np.isfinite(cmp.scale):
        typer.echo(f"poses after the similarity alignment of A onto B (scale {cmp.scale:.5f})")
    for note in cmp.notes:
        typer.echo(f"note: {note}")
    if out is not None:
        from calib.figures import write_comparison_figures
        from mvbench import _atomic

        _atomic.write_text(out / "comparison.csv", cmp.table.to_csv(index=False))
        figs = write_comparison_figures(cmp, out, label_a=f"A {first.name}", label_b=f"B {second.name}")
        typer.echo(f"wrote {out / 'comparison.csv'} and {len(figs)} figure(s) in {out}")
