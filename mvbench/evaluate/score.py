"""Per-recording metric computation: pure arrays in, ``{metric: (sum, n)}`` out.

Every metric is returned as a *sum* and a *count* so that per-infant values pool frames, cameras
and recordings (sum of sums / sum of counts), never a mean of means. For a fraction (GC, PCK) the
sum is the number of hits. A metric a model cannot provide (a layout without the joints, no 3D
output) is ``(0.0, 0)`` — reported as NaN with n = 0, never as 0.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Float, Int

from mvbench.layouts import JOINT_SETS, get_layout, joint_set, mapping, missing_joints
from mvbench.triangulation import TriangulationParams

if TYPE_CHECKING:
    from mvbench.camera import Rig
    from mvbench.triangulation import Triangulation

METRICS = (
    "reproj_px",
    "gc5",
    "gc10",
    "pck2_body",
    "pck5_body",
    "pck10_body",
    "pck2_face",
    "pck5_face",
    "pck10_face",
    "pck10_all",
    "pa_mpjpe_core11_mm",
    "pa_mpjpe_core13_mm",
    "pa_mpjpe_mhr70_mm",
)
MULTIVIEW_METRICS = ("reproj_px", "gc5", "gc10")
PCK_METRICS = tuple(m for m in METRICS if m.startswith("pck"))
LOWER_IS_BETTER = {"reproj_px", "pa_mpjpe_core11_mm", "pa_mpjpe_core13_mm", "pa_mpjpe_mhr70_mm"}

Sums = dict  # metric id -> (sum, n)


@dataclasses.dataclass(frozen=True)
class ScoreParams:
    """Scoring parameters (the published protocol's defaults).

    Attributes:
        conf_gate: a model's detections with confidence > this enter reprojection / GC.
        ref_conf_gate: reference keypoints with confidence ≥ this enter PCK.
        min_joints: PA-MPJPE frames with fewer valid joints are skipped and counted.
        sigma_mm, refine: robust triangulation parameters (the model's own 2D and the reference).

    The triangulation's defaults are :class:`~mvbench.triangulation.TriangulationParams`'.
    """

    conf_gate: float = TriangulationParams.conf_gate
    ref_conf_gate: float = 0.3
    min_joints: int = 4
    sigma_mm: float = TriangulationParams.sigma_mm
    refine: bool = TriangulationParams.refine

    @property
    def triangulation(self) -> TriangulationParams:
        """The robust triangulation of a model's own 2D keypoints (gated at ``conf_gate``)."""
        return TriangulationParams(
            method="robust", sigma_mm=self.sigma_mm, conf_gate=self.conf_gate, refine=self.refine
        )


@dataclasses.dataclass(frozen=True)
class ModelOutput:
    """One model's output on a recording, its cameras stacked in the rig's order.

    Attributes:
        keypoints: ``[C, T, Jm, 3]`` the model's 2D px + confidence (NaN = missing).
        layout: the model's layout name.
        keypoints_3d: ``[C, T, Jm, 3]`` camera-frame mm, or ``None`` (no PA-MPJPE).
    """

    keypoints: Float[np.ndarray, "cams frames jm 3"]
    layout: str
    keypoints_3d: Float[np.ndarray, "cams frames jm 3"] | None = None


def empty_sums() -> Sums:
    return {m: (0.0, 0) for m in METRICS}


def shared_indices(
    set_name: str, layout_a: str, layout_b: str
) -> tuple[Int[np.ndarray, " n"], Int[np.ndarray, " n"]]:
    """Indices in ``layout_a`` and ``layout_b`` of the named set's joints present in both, by name."""
    a, b = get_layout(layout_a), get_layout(layout_b)
    names = [n for n in JOINT_SETS[set_name] if n in a.index and n in b.index]
    return a.indices(names), b.indices(names)


def triangulate_joints(
    rig: Rig,
    kp2d: Float[np.ndarray, "cams frames joints 3"],
    joints: Int[np.ndarray, " j"],
    params: ScoreParams,
) -> Triangulation:
    """Robust triangulation of ``kp2d[:, :, joints]`` (``[C, T, J, 3]``) → ``Triangulation``."""
    from mvbench.triangulation import triangulate

    # gathered contiguous and widened once (kp2d[:, :, joints] is a strided copy that the
    # triangulation would widen and then copy again to flatten)
    kp = np.take(kp2d, np.asarray(joints), axis=2).astype(np.float64)
    with np.errstate(all="ignore"):  # near-singular systems come back NaN and counted, not as warnings
        return triangulate(rig, kp, params.triangulation)


def multiview_sums(
    rig: Rig,
    kp2d: Float[np.ndarray, "cams frames jm 3"],
    points_world: Float[np.ndarray, "frames joints 3"],
    params: ScoreParams,
    joints: Int[np.ndarray, " joints"] | None = None,
    points_cam: Float[np.ndarray, "cams frames joints 3"] | None = None,
) -> tuple[Sums, dict]:
    """Reprojection error and GC_5/GC_10 of ``points_world`` ``[T, J, 3]`` against ``kp2d[:, :, joints]``
    (``kp2d`` ``[C, T, Jm, 3]``; ``joints`` None: all its columns), over detections with confidence
    > ``params.conf_gate``; a NaN 3D point is a GC miss and is left out of the mean error.
    ``points_cam``: ``rig.world_to_camera(points_world)`` when the caller has it.

    Returns:
        ``(sums, per_camera)``; ``per_camera`` holds ``[C]`` lists: ``gated`` detections,
        ``reprojected`` (gated with a 3D point), ``reproj_sum_px`` over those, ``gc5_hits``,
        ``gc10_hits`` — so one badly calibrated camera shows.
    """
    from mvbench.metrics.reprojection import counts_kernels, project_camera_points, rig_to_camera

    kp = np.asarray(kp2d)
    kp = np.ascontiguousarray(kp if kp.dtype in (np.float32, np.float64) else kp.astype(np.float64))
    joints = np.arange(kp.shape[2]) if joints is None else np.asarray(joints, dtype=np.int64)
    pts = np.asarray(points_world, dtype=np.float64)
    if (
        kp.ndim != 4
        or kp.shape[0] != len(rig)
        or kp.shape[1] != pts.shape[0]
        or pts.shape[1:] != (joints.size, 3)
    ):
        raise ValueError(
            f"keypoints {kp.shape} (joints {joints.size}) do not match rig of {len(rig)} cameras and "
            f"points {pts.shape}"
        )
    if points_cam is None:
        points_cam = rig_to_camera(rig, pts)
    proj = np.ascontiguousarray(project_camera_points(rig, points_cam))  # [C, T, J, 2], full distortion model
    C = len(rig)
    sel = np.empty(proj[..., 0].size)
    zeroed = np.empty((C, proj[0, ..., 0].size))
    counts = np.empty((C, 4), dtype=np.int64)
    n = counts_kernels().multiview_counts(
        proj, kp, joints, float(params.conf_gate), 5.0, 10.0, sel, zeroed, counts
    )
    out = {"reproj_px": _pair(float(sel[:n].mean()), n) if n else (0.0, 0)}
    gated = int(counts[:, 0].sum())
    for d, col in ((5, 2), (10, 3)):
        out[f"gc{d}"] = _pair(float(int(counts[:, col].sum()) / gated), gated) if gated else (0.0, 0)
    per_camera = dict(
        gated=counts[:, 0].tolist(),
        reprojected=counts[:, 1].tolist(),
        reproj_sum_px=zeroed.sum(1).tolist(),
        gc5_hits=counts[:, 2].tolist(),
        gc10_hits=counts[:, 3].tolist(),
    )
    return out, per_camera


def pck_sums(
    pred2d: Float[np.ndarray, "cams frames jp 3"],
    pred_layout: str,
    ref2d: Float[np.ndarray, "cams frames jr 3"],
    ref_layout: str,
    params: ScoreParams,
) -> Sums:
    """Same-view PCK@2/5/10 px of ``pred2d`` ``[C, T, Jp, 3]`` against ``ref2d`` ``[C, T, Jr, 3]``.

    Groups body (0–69), face (70–307), all, restricted to the joints the predicting layout has;
    reference keypoints with confidence ≥ ``params.ref_conf_gate`` are counted; a NaN prediction is
    a miss. A group the model has none of gives ``(0.0, 0)``.
    """
    from mvbench.metrics.pck import pck_counts_paired

    src, dst = mapping(pred_layout, ref_layout)  # the reference joints the model has, by name
    ref_lay = get_layout(ref_layout)
    col = np.full(len(ref_lay), -1)
    col[dst] = np.arange(dst.size)  # reference joint → its column in the counts
    radii = sorted({int(m[3:].split("_")[0]) for m in PCK_METRICS})
    if _same_points(
        pred2d, ref2d, src, dst
    ):  # the reference source scored as a model: every counted point hits
        ref = np.asarray(ref2d, dtype=np.float64)  # the gate compared in float64, as pck_counts does
        counted = (np.isfinite(ref[..., :2]).all(-1) & (ref[..., 2] >= params.ref_conf_gate)).reshape(
            -1, ref.shape[-2]
        )
        counted = np.count_nonzero(counted, axis=0).astype(np.int64)
        hits = np.repeat(counted[None], len(radii), axis=0)
    else:
        hits, counted = pck_counts_paired(
            pred2d, src, ref2d, dst, [float(r) for r in radii], conf_gate=params.ref_conf_gate
        )
    out = {}
    for m in PCK_METRICS:
        r, group = int(m[3:].split("_")[0]), m.split("_")[1]
        cols = col[joint_set(group, ref_lay)]
        cols = cols[cols >= 0]
        n = int(counted[cols].sum())
        out[m] = _pair(float(hits[radii.index(r), cols].sum() / n), n) if n else (0.0, 0)
    return out


def _same_points(pred2d: np.ndarray, ref2d: np.ndarray, src: np.ndarray, dst: np.ndarray) -> bool:
    """Whether the prediction's pixels are the reference's own at every joint (same joints in the
    same order, equal or both NaN): then every distance is 0 (the radii are positive)."""
    J = ref2d.shape[-2]
    if (
        pred2d.shape != ref2d.shape
        or src.size != J
        or not (np.array_equal(src, np.arange(J)) and np.array_equal(dst, np.arange(J)))
    ):
        return False
    return bool(np.array_equal(pred2d[..., :2], ref2d[..., :2], equal_nan=True))


def pa_sums(
    pred3d_cam: Float[np.ndarray, "cams frames jm 3"],
    ref_cam: Float[np.ndarray, "cams frames joints 3"],
    params: ScoreParams,
    joints: Int[np.ndarray, " joints"] | None = None,
) -> tuple[tuple[float, int], int]:
    """PA-MPJPE per frame and camera of ``pred3d_cam[:, :, joints]`` vs ``ref_cam`` (``[C, T, J, 3]``
    camera frame mm, same joints; ``joints`` None: all of ``pred3d_cam``'s). A joint is used only
    where both are finite.

    Returns:
        ``((sum of per-frame errors mm, n frames scored), n frames skipped)``; frames where the model
        has no 3D at all are not counted as skipped.
    """
    from mvbench.metrics.procrustes import PA_SCORED, PA_SKIPPED, pa_mpjpe_frames

    Jm = pred3d_cam.shape[-2]
    joints = np.arange(Jm) if joints is None else np.asarray(joints, dtype=np.int64)
    pred = np.asarray(pred3d_cam)
    pred = np.ascontiguousarray(pred if pred.dtype in (np.float32, np.float64) else pred.astype(np.float64))
    pred = pred.reshape(-1, Jm, 3)  # float32 or float64 as given: each value widened exactly in the kernel
    ref = np.asarray(ref_cam, dtype=np.float64).reshape(-1, joints.size, 3)
    err, status = pa_mpjpe_frames(pred, joints, ref, min_joints=params.min_joints)
    scored = status == PA_SCORED
    # the scored frames' errors summed in frame order (np.sum's pairwise order, as before)
    return (float(err[scored].sum()), int(np.count_nonzero(scored))), int(
        np.count_nonzero(status == PA_SKIPPED)
    )


def score_recording(
    rig: Rig,
    model: ModelOutput,
    ref_points: Float[np.ndarray, "frames jr 3"],
    ref_layout: str,
    ref2d: Float[np.ndarray, "cams frames jr 3"] | None,
    params: ScoreParams = ScoreParams(),
    own_points: Float[np.ndarray, "frames jn 3"] | None = None,
) -> tuple[Sums, dict]:
    """All metrics of one model on one recording.

    Args:
        rig: the session's :class:`~mvbench.Rig` (``C`` cameras, order of the arrays).
        model: the model's 2D, layout and 3D (:class:`ModelOutput`).
        ref_points: ``[T, Jr, 3]`` triangulated reference, world mm (NaN where not triangulated).
        ref_layout: the reference's layout.
        ref2d: ``[C, T, Jr, 3]`` the reference's 2D for same-view PCK, or ``None`` (PCK not scored
            on this recording).
        params: :class:`ScoreParams`.
        own_points: ``[T, Jn, 3]`` precomputed robust triangulation of the model's non-facial joints
            (reused when the model is the reference source itself).

    Returns:
        ``(sums, extra)``: ``{metric: (sum, n)}`` for all of :data:`METRICS`, and counts
        (``tri_failed``: non-facial points the model's own 2D could not triangulate;
        ``pa_skipped_<set>``: frame × camera pairs with 3D but fewer than ``min_joints`` valid joints;
        ``pa_unscored_<set>``: the one-line reason a set was not scored, when a layout lacks joints
        of it, e.g. COCO-17's neck for core11; ``per_camera``: the multi-view counts per camera,
        see :func:`multiview_sums`).
    """
    from mvbench.metrics.reprojection import rig_to_camera

    model2d, model_layout, model3d = model.keypoints, model.layout, model.keypoints_3d
    sums, extra = empty_sums(), {}
    nonfacial = joint_set("nonfacial", model_layout)
    if nonfacial.size:
        if own_points is None:
            own_points = triangulate_joints(rig, model2d, nonfacial, params).points
        extra["tri_failed"] = int((~np.isfinite(own_points).all(-1)).sum())
        own_cam = rig_to_camera(rig, own_points)  # [C, T, Jn, 3]: reprojected here, mhr70's reference below
        mv, extra["per_camera"] = multiview_sums(
            rig, model2d, own_points, params, joints=nonfacial, points_cam=own_cam
        )
        sums.update(mv)
    if ref2d is not None:
        sums.update(pck_sums(model2d, model_layout, ref2d, ref_layout, params))
    if model3d is not None:
        for set_name in ("core11", "core13"):
            lacking = missing_joints(set_name, model_layout, ref_layout)
            if lacking:  # never score a different set under this set's name
                extra[f"pa_unscored_{set_name}"] = (
                    f"pa_mpjpe_{set_name}_mm not scored: layout "
                    f"{_lacking_layout(lacking, model_layout, ref_layout)} has no "
                    f"{', '.join(lacking)}"
                )
                continue
            im, ir = shared_indices(set_name, model_layout, ref_layout)
            if im.size:  # [C, T, J, 3]: the set's reference joints in every camera's frame (per point)
                sums[f"pa_mpjpe_{set_name}_mm"], extra[f"pa_skipped_{set_name}"] = pa_sums(
                    model3d, rig_to_camera(rig, np.take(ref_points, ir, axis=1)), params, joints=im
                )
        if nonfacial.size and own_points is not None:
            # own_points is indexed like `nonfacial`; keep the mhr70 names among them
            names = [get_layout(model_layout).keypoints[i] for i in nonfacial]
            mhr70 = set(JOINT_SETS["mhr70"])
            sel = np.array([k for k, n in enumerate(names) if n in mhr70], dtype=np.int64)
            if sel.size:
                ref_cam = own_cam if sel.size == own_cam.shape[2] else np.take(own_cam, sel, axis=2)
                sums["pa_mpjpe_mhr70_mm"], extra["pa_skipped_mhr70"] = pa_sums(
                    model3d, ref_cam, params, joints=nonfacial[sel]
                )
    return sums, extra


def _lacking_layout(lacking: list[str], model_layout: str, ref_layout: str) -> str:
    return model_layout if lacking[0] not in get_layout(model_layout).index else ref_layout


def _pair(value: float, n: int) -> tuple[float, int]:
    n = int(n)
    return (float(value) * n if n else 0.0, n)
