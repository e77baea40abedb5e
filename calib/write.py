"""A calibration's outputs written as one set: the calibration file, its report and its figures."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from calib.figures import write_figures
from mvbench import _atomic
from mvbench.calibfiles import write_rig
from mvbench.errors import InputError

if TYPE_CHECKING:
    from calib.report import CalibrationReport
    from mvbench.camera import Rig


def write_calibration(
    out: Path, report: Path, rig: Rig, rep: CalibrationReport, board_points: np.ndarray | None
) -> list[Path]:
    """The calibration TOML, its report and (with ``board_points``) the figures, written in full
    into a staging folder first and then moved into place: a failing write leaves every earlier
    file as it was (the error names the file that could not be written). Returns the figures
    written.

    Raises:
        InputError: naming the file that could not be written.
    """
    for target in (out, report):
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(target, f"cannot write {target.name} ({exc.strerror or exc})") from None
    _atomic.remove_stale(out.parent, recursive=False)  # a killed calibrate's staging folder
    with _atomic.staging_dir(out) as stage:
        moves = []
        if board_points is not None:
            fig_stage = stage / "figures"
            try:
                figs = write_figures(rep, rig, fig_stage, obj=board_points)
            except OSError as exc:
                raise InputError(report.parent, f"cannot write the figures ({exc.strerror or exc})") from None
            moves += [(f, report.parent / f.name) for f in figs]
        for target, write in ((report, rep.save), (out, lambda p: write_rig(rig, p))):
            staged = stage / f"{len(moves)}_{target.name}"
            try:
                write(staged)
            except OSError as exc:
                raise InputError(target, f"cannot write {target.name} ({exc.strerror or exc})") from None
            moves.append((staged, target))
        for src, dst in moves:  # everything is written: now replace, the calibration TOML last
            try:
                _atomic.replace(src, dst)
            except OSError as exc:
                raise InputError(dst, f"cannot write {dst.name} ({exc.strerror or exc})") from None
        return [dst for _, dst in moves[:-2]]
