"""The calibration figures people look at (PNG, matplotlib's Agg backend):

* ``coverage.png`` — per camera, every detected corner where it lies in the image, coloured by
  the detector that found it (bare patches are where the distortion is extrapolated);
* ``residuals.png`` — per camera, the final reprojection residual of every corner as a vector
  (magnified), so a bad view or a corner of the image the model does not fit stands out;
* ``lens_regions.png`` — per camera, the RMS residual in each of 3 x 3 image regions (the lens's
  quality across the field; blank regions: the board never got there, the lens is extrapolated);
* ``rig.png`` — the rig from above (world x–y): camera centres with their viewing directions and
  the board's centre at every frame of the bundle adjustment;
* ``lens_compare.png``, ``rig_compare.png`` — two calibrations of one rig side by side
  (:func:`write_comparison_figures`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calib.report import CalibrationReport
from mvbench.camera import Rig
from mvbench.rotations import rotvec_to_matrix


def _saver(out_dir: str | Path):
    """``(save(fig, name), written)``: each figure written atomically as ``out_dir/name`` (PNG)."""
    import matplotlib.pyplot as plt

    from mvbench.io import atomic_path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def save(fig, name):
        path = out / name
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=90)
        plt.close(fig)
        written.append(path)

    return save, written


def _finish(fig, axes, used: int, title: str, save, name: str) -> None:
    """Blank the unused panels of a grid, title the figure and save it."""
    for ax in axes.flat[used:]:
        ax.axis("off")
    fig.suptitle(title)
    fig.tight_layout()
    save(fig, name)


def _grid(n):
    cols = int(np.ceil(np.sqrt(n)))
    return int(np.ceil(n / cols)), cols


def write_figures(
    report: CalibrationReport, rig: Rig, out_dir: str | Path, obj: np.ndarray | None = None
) -> list[Path]:
    """Draw the figures of ``report`` into ``out_dir`` (atomically each); returns their paths.

    Args:
        report: a report from :func:`calib.calibrate` (with its ``detections``).
        rig: the calibrated rig.
        out_dir: folder (created).
        obj: the board's ``[N, 3]`` points (the rig view draws the board poses only with them).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    save, written = _saver(out_dir)
    det = report.detections
    names = det.names
    C = len(names)
    rows, cols = _grid(C)

    # coverage
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), squeeze=False)
    methods = sorted({m for m in det.method.ravel().tolist() if m})
    colours = {m: f"C{i}" for i, m in enumerate(methods)}
    for c in range(C):
        ax = axes.flat[c]
        w, h = det.sizes[c]
        for m in methods:
            sel = det.method[c] == m
            pts = det.corners[c, sel].reshape(-1, 2)
            ax.plot(pts[:, 0], pts[:, 1], ".", ms=2, color=colours[m], label=f"{m} ({int(sel.sum())} views)")
        ax.set_xlim(0, w)
        ax.set_ylim(h, 0)
        ax.set_aspect("equal")
        ax.set_title(f"{names[c]}: coverage {100 * report.cameras[c].coverage:.0f}%", fontsize=9)
        ax.legend(fontsize=6, loc="upper right")
    _finish(fig, axes, C, "detected corners per camera", save, "coverage.png")

    ba = report.bundle
    if ba is not None:
        fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), squeeze=False)
        cam, uv, res = ba.cam_index, ba.observed_px, ba.residuals_px
        scale = 50.0
        for c in range(C):
            ax = axes.flat[c]
            w, h = det.sizes[c]
            m = cam == c
            inl = m & ba.inlier
            ax.quiver(
                uv[inl, 0],
                uv[inl, 1],
                res[inl, 0] * scale,
                res[inl, 1] * scale,
                angles="xy",
                scale_units="xy",
                scale=1,
                width=0.002,
                color="C0",
            )
            out_ = m & ~ba.inlier
            ax.plot(uv[out_, 0], uv[out_, 1], "x", color="C3", ms=3)
            ax.set_xlim(0, w)
            ax.set_ylim(h, 0)
            ax.set_aspect("equal")
            ax.set_title(
                f"{names[c]}: RMS {report.cameras[c].rms_px:.2f} px (vectors x{scale:g})", fontsize=9
            )
        _finish(fig, axes, C, "reprojection residuals (x: outliers)", save, "residuals.png")

    if any(c.region_rms_px for c in report.cameras):
        fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.8 * rows), squeeze=False)
        vmax = max(
            [v for c in report.cameras for row in c.region_rms_px for v in row if v is not None] + [0.5]
        )
        for ax, cam in zip(axes.flat, report.cameras):
            grid = np.array([[np.nan if v is None else v for v in row] for row in cam.region_rms_px], float)
            ax.imshow(grid, cmap="viridis", vmin=0, vmax=vmax)
            for (i, j), v in np.ndenumerate(grid):
                n = cam.region_points[i][j]
                ax.text(
                    j,
                    i,
                    "no corner" if n == 0 else f"{v:.2f} px\n{n} pts",
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="w" if n and v < 0.6 * vmax else "k",
                )
            ax.set_xticks([])
            ax.set_yticks([])
            missed = f"; corners never reached: {', '.join(cam.corners_missed)}" if cam.corners_missed else ""
            ax.set_title(f"{cam.name}: RMS by image region{missed}", fontsize=8)
        _finish(
            fig,
            axes,
            C,
            "lens quality across the field (reprojection RMS per image region)",
            save,
            "lens_regions.png",
        )

    if not report.intrinsics_only:
        fig, ax = plt.subplots(figsize=(6, 6))
        centres = np.stack([c.center for c in rig])
        axis = np.stack([c.R[2] for c in rig])  # viewing direction in the world
        span = max(np.ptp(centres[:, :2], axis=0).max(), 1.0)
        ax.quiver(
            centres[:, 0],
            centres[:, 1],
            axis[:, 0] * 0.15 * span,
            axis[:, 1] * 0.15 * span,
            angles="xy",
            scale_units="xy",
            scale=1,
            color="C0",
        )
        ax.plot(centres[:, 0], centres[:, 1], "o", color="C0")
        for c, p in zip(rig, centres):
            ax.annotate(c.name, p[:2], fontsize=8, xytext=(3, 3), textcoords="offset points")
        if ba is not None and obj is not None:
            # board poses are in the bundle's world (camera 0): map them with camera 0's final pose
            R0, t0 = rig[0].R, rig[0].t
            Rb = rotvec_to_matrix(ba.board_rvec)
            mid = np.einsum("fij,j->fi", Rb, obj.mean(0)) + ba.board_t  # camera-0 frame
            mid_w = np.einsum("ji,fj->fi", R0, mid - t0)
            ax.plot(mid_w[:, 0], mid_w[:, 1], ".", ms=3, color="C1", label="board centre per frame")
            ax.legend(fontsize=8)
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_title(f"rig from above (world: {report.world})")
        fig.tight_layout()
        save(fig, "rig.png")
    return written


def write_comparison_figures(cmp, out_dir: str | Path, label_a: str = "A", label_b: str = "B") -> list[Path]:
    """The figures of :func:`calib.compare.compare_calibrations` into ``out_dir``:

    * ``lens_compare.png`` — per camera, each calibration's lens displacement across the image
      (arrows, magnified to be seen), titled with the focal, principal point and lens differences;
    * ``rig_compare.png`` — the camera centres from above, the first rig aligned onto the second
      (when both have extrinsics).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    save, written = _saver(out_dir)
    rows_t = cmp.table.set_index("camera")
    names = list(cmp.field)
    rows, cols = _grid(len(names))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.6 * rows), squeeze=False)
    biggest = max(
        float(np.nanmax(np.linalg.norm(np.concatenate([d[1], d[2]]), axis=1))) for d in cmp.field.values()
    )
    for ax, name in zip(axes.flat, names):
        px, da, db = cmp.field[name]
        w, h = px.max(0) + 1
        xs, ys = np.unique(px[:, 0]), np.unique(px[:, 1])  # a coarser grid of arrows than the sampled one
        keep = np.isin(px[:, 0], xs[::4]) & np.isin(px[:, 1], ys[::3])
        scale = 0.1 * max(w, h) / max(biggest, 1e-9)
        for d, colour, label in ((da, "C0", label_a), (db, "C3", label_b)):
            if np.isfinite(d).any():
                ax.quiver(
                    px[keep, 0],
                    px[keep, 1],
                    d[keep, 0] * scale,
                    d[keep, 1] * scale,
                    angles="xy",
                    scale_units="xy",
                    scale=1,
                    width=0.006,
                    color=colour,
                    label=label,
                    alpha=0.8,
                )
        r = rows_t.loc[name]
        ax.set_xlim(-0.05 * w, 1.05 * w)
        ax.set_ylim(1.05 * h, -0.05 * h)
        ax.set_aspect("equal")
        ax.set_title(
            f"{name}: focal {r.focal_diff_pct:+.2f} %, principal point {r.pp_diff_px:.1f} px\n"
            f"lens up to {r.lens_a_max_px:.1f} | {r.lens_b_max_px:.1f} px, differ by "
            f"{r.lens_diff_max_px:.1f} px (arrows x{scale:.0f})",
            fontsize=8,
        )
        ax.legend(fontsize=6, loc="upper right")
    _finish(
        fig,
        axes,
        len(names),
        f"lens displacement across the image: {label_a} against {label_b}",
        save,
        "lens_compare.png",
    )

    if cmp.aligned_centres is not None:
        ca, cb = cmp.aligned_centres
        fig, ax = plt.subplots(figsize=(6, 6))
        ax.plot(cb[:, 0], cb[:, 1], "o", color="C3", label=label_b)
        ax.plot(ca[:, 0], ca[:, 1], "x", color="C0", label=f"{label_a}, aligned (scale {cmp.scale:.4f})")
        for name, p, q in zip(names, ca, cb):
            ax.plot([p[0], q[0]], [p[1], q[1]], "-", color="0.5", lw=0.8)
            ax.annotate(
                f"{name}: {rows_t.loc[name].centre_mm:.0f} mm, {rows_t.loc[name].rotation_deg:.2f}°",
                q[:2],
                fontsize=7,
                xytext=(3, 3),
                textcoords="offset points",
            )
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.legend(fontsize=8)
        ax.set_title("camera centres from above (world of the second calibration)")
        fig.tight_layout()
        save(fig, "rig_compare.png")
    return written
