"""Two calibrations of one rig side by side, or an estimate against the truth.

* :func:`compare_rigs` — an estimated rig against the truth: focal, rotation and centre errors
  after a similarity alignment of the camera centres (Umeyama, :func:`mvbench.metrics.umeyama`);
* :func:`compare_calibrations` — two calibrations of the same cameras (another tool's against
  this one's, or one session's against another's), per camera: focal length and principal point,
  the distortion as the image displacement it causes across the field (px), the pose after the
  best similarity alignment of the rigs, and — given 2D keypoints of a recording — the
  reprojection error each calibration leaves on them (:func:`reprojection_by_camera`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Float

from mvbench.camera import Camera, Rig
from mvbench.errors import InputError
from mvbench.metrics import umeyama

FIELD_GRID = (33, 19)  # points across x and y of the image where lens displacements are sampled


def _aligned_poses(a: Rig, b: Rig) -> tuple[np.ndarray, np.ndarray, float]:
    """``(rotation_deg [C], centre_mm [C], scale)`` of ``a``'s cameras against ``b``'s after the
    similarity that best maps ``a``'s centres onto ``b``'s (with fewer than 3 cameras, points 1 m
    along the optical axes join the centres)."""
    ca, cb = np.stack([c.center for c in a]), np.stack([c.center for c in b])
    s, Ra, ta = _similarity(a, b)
    aligned = (s * (Ra @ ca.T)).T + ta
    # a world point X_b = s Ra X_a + ta, so camera rotation in b's world: R_a Ra^T
    dR = np.einsum("cij,ckj->cik", b.R, np.einsum("cij,kj->cik", a.R, Ra))
    cos = np.clip((np.trace(dR, axis1=1, axis2=2) - 1) / 2, -1, 1)
    return np.degrees(np.arccos(cos)), np.linalg.norm(aligned - cb, axis=1), float(s)


def compare_rigs(estimate: Rig, truth: Rig) -> dict[str, np.ndarray]:
    """Per-camera errors of ``estimate`` against ``truth`` (same camera names and order).

    Returns:
        dict of ``[C]`` arrays: ``focal_rel`` (|f − f_true| / f_true, fx and fy worst),
        ``rotation_deg`` (angle of R_true R_est_aligned^T), ``centre_mm`` (after the
        similarity that best maps estimated centres onto true ones; with fewer than 3 cameras
        points 1 m along the optical axes join the centres); plus ``scale`` (scalar).
    """
    est = estimate.subset(truth.names)
    rot, centre, s = _aligned_poses(est, truth)
    fe = np.stack([[c.K[0, 0], c.K[1, 1]] for c in est])
    ft = np.stack([[c.K[0, 0], c.K[1, 1]] for c in truth])
    return {
        "focal_rel": np.abs(fe / ft - 1).max(1),
        "rotation_deg": rot,
        "centre_mm": centre,
        "scale": np.float64(s),
    }


def field_points(size: tuple[int, int], grid: tuple[int, int] = FIELD_GRID) -> Float[np.ndarray, "n 2"]:
    """A ``grid`` of pixels spanning the whole image, corners included (``[gx * gy, 2]``)."""
    w, h = size
    gx, gy = np.meshgrid(np.linspace(0, w - 1, grid[0]), np.linspace(0, h - 1, grid[1]))
    return np.stack([gx.ravel(), gy.ravel()], 1)


def lens_displacement(cam: Camera, pixels: Float[np.ndarray, "n 2"]) -> Float[np.ndarray, "n 2"]:
    """How far the camera's lens moves each image point, px: ``pixels`` (as imaged) minus where an
    ideal pinhole camera with the same ``K`` would have imaged the same ray (NaN where the
    undistortion has no answer)."""
    return np.asarray(pixels, np.float64) - cam.undistort_pixels(pixels)


@dataclasses.dataclass
class CalibrationComparison:
    """What :func:`compare_calibrations` found.

    Attributes:
        table: one row per camera (pandas DataFrame; the columns are described in
            ``docs/calibration.md``): focal lengths and their difference (%), principal points and
            their distance (px), each lens's largest displacement across the field and the largest
            and RMS difference between the two (px), and the rotation (°) and centre distance (mm)
            after the rigs' similarity alignment (NaN when a rig has no extrinsics).
        pairs: ``(camera of a, camera of b)`` names, in ``a``'s order.
        rule: how cameras were paired (``name``, ``number``, ``order``).
        scale: the alignment's scale (b per a; NaN when poses are not compared).
        notes: lines worth reading (sizes that differ, poses not compared and why).
        field: camera of ``a`` → ``(pixels [n, 2], displacement of a [n, 2], of b [n, 2])``.
        aligned_centres: ``(centres of a mapped into b's world [C, 3], centres of b [C, 3])`` or None.
    """

    table: "object"
    pairs: list[tuple[str, str]]
    rule: str
    scale: float
    notes: list[str]
    field: dict
    aligned_centres: tuple | None = None


def _has_extrinsics(rig: Rig) -> str:
    """Why ``rig``'s poses cannot be compared ("" when they can)."""
    from mvbench import validation

    try:
        validation.check_rig_triangulable(rig, None)
    except InputError as exc:
        return exc.problem.split(":")[0]
    return ""


def compare_calibrations(a: Rig, b: Rig, grid: tuple[int, int] = FIELD_GRID) -> CalibrationComparison:
    """Two calibrations of the same cameras, camera by camera (see :class:`CalibrationComparison`).

    Cameras are paired by name, else by the number in their names, else by order
    (:func:`mvbench.interop.matching.match_cameras`); ``b``'s cameras that have no partner in ``a``
    are left out. The lens displacement of both is sampled on the same ``grid`` of ``a``'s image.

    Raises:
        InputError: the cameras cannot be paired.
    """
    import pandas as pd

    from mvbench.interop.matching import match_cameras

    mapping, rule = match_cameras(b.names, a.names, where="the second calibration")
    inverse = {v: k for k, v in mapping.items()}
    pairs = [(n, inverse[n]) for n in a.names if n in inverse]
    if not pairs:
        raise InputError(None, "the two calibrations have no camera in common")
    ra = a.subset([p for p, _ in pairs])
    rb = Rig([b[q].replace(name=p) for p, q in pairs], b.metadata)
    notes = (
        [f"cameras paired by {rule}: " + ", ".join(f"{p} ↔ {q}" for p, q in pairs)] if rule != "name" else []
    )
    rows, field = [], {}
    for (p, q), ca, cb in zip(pairs, ra, rb):
        px = field_points(ca.size, grid)
        da = lens_displacement(ca, px)
        db = lens_displacement(cb, px) if cb.size == ca.size else np.full_like(da, np.nan)
        if cb.size != ca.size:
            notes.append(
                f"{p}: image sizes differ ({ca.size[0]}x{ca.size[1]} against {cb.size[0]}x{cb.size[1]}); "
                "lens displacements not compared"
            )
        field[p] = (px, da, db)
        diff = np.linalg.norm(da - db, axis=1)
        fa, fb = np.array([ca.K[0, 0], ca.K[1, 1]]), np.array([cb.K[0, 0], cb.K[1, 1]])
        rel = fb / fa - 1
        rows.append(
            {
                "camera": p,
                "camera_b": q,
                "fx_a": ca.K[0, 0],
                "fx_b": cb.K[0, 0],
                "fy_a": ca.K[1, 1],
                "fy_b": cb.K[1, 1],
                "focal_diff_pct": 100 * rel[np.argmax(np.abs(rel))],
                "cx_a": ca.K[0, 2],
                "cy_a": ca.K[1, 2],
                "cx_b": cb.K[0, 2],
                "cy_b": cb.K[1, 2],
                "pp_diff_px": float(np.hypot(cb.K[0, 2] - ca.K[0, 2], cb.K[1, 2] - ca.K[1, 2])),
                "lens_a_max_px": float(np.nanmax(np.linalg.norm(da, axis=1))),
                "lens_b_max_px": float(np.nanmax(np.linalg.norm(db, axis=1)))
                if np.isfinite(db).any()
                else np.nan,
                "lens_diff_max_px": float(np.nanmax(diff)) if np.isfinite(diff).any() else np.nan,
                "lens_diff_rms_px": float(np.sqrt(np.nanmean(diff**2)))
                if np.isfinite(diff).any()
                else np.nan,
            }
        )
    table = pd.DataFrame(rows)
    why = [
        f"{name}: {w}" for name, w in (("first", _has_extrinsics(ra)), ("second", _has_extrinsics(rb))) if w
    ]
    scale, centres = float("nan"), None
    if why or len(pairs) < 2:
        table["rotation_deg"] = np.nan
        table["centre_mm"] = np.nan
        notes.append("poses not compared: " + ("; ".join(why) if why else "a single camera"))
    else:
        rot, centre, scale = _aligned_poses(ra, rb)
        table["rotation_deg"], table["centre_mm"] = rot, centre
        s, Ra, ta = _similarity(ra, rb)
        centres = ((s * (Ra @ np.stack([c.center for c in ra]).T)).T + ta, np.stack([c.center for c in rb]))
    return CalibrationComparison(table, pairs, rule, scale, notes, field, centres)


def _similarity(a: Rig, b: Rig):
    """``(s, R, t)`` of the similarity that best maps ``a``'s camera centres onto ``b``'s."""
    ca, cb = np.stack([c.center for c in a]), np.stack([c.center for c in b])
    if len(ca) >= 3:
        return umeyama(ca, cb)
    # two centres don't fix a rotation: add a point 1 m along each optical axis
    return umeyama(
        np.concatenate([ca, ca + 1000 * np.stack([c.R[2] for c in a])]),
        np.concatenate([cb, cb + 1000 * np.stack([c.R[2] for c in b])]),
    )


def reprojection_by_camera(
    rig: Rig, keypoints: Float[np.ndarray, "cams frames joints 3"], gate: float = 0.5
) -> tuple[Float[np.ndarray, " cams"], Float[np.ndarray, " cams"], np.ndarray]:
    """Triangulate ``keypoints`` (``[C, T, J, 3]`` px, px, confidence) across ``rig`` with the
    default robust method and reproject them: per camera the mean and median error (px) over the
    detections whose confidence is above ``gate``, and their count. Points that fail to
    triangulate leave their detections out."""
    from mvbench.metrics.reprojection import reprojection_errors
    from mvbench.triangulation import triangulate

    kp = np.asarray(keypoints, np.float64)
    tri = triangulate(rig, kp)
    err = reprojection_errors(rig, tri.points, kp)
    ok = (kp[..., 2] > gate) & np.isfinite(kp[..., :2]).all(-1) & np.isfinite(err)
    C = kp.shape[0]
    e = np.where(ok, err, np.nan).reshape(C, -1)
    n = ok.reshape(C, -1).sum(1)
    mean, med = np.full(C, np.nan), np.full(C, np.nan)
    has = n > 0
    mean[has] = np.nanmean(e[has], axis=1)
    med[has] = np.nanmedian(e[has], axis=1)
    return mean, med, n
