"""A model's people in one camera matched to the subject's reference: which of them is the subject.

Per frame, each of the model's people is compared with the subject's 3D reference projected into
the camera (with the full lens model), over the joints both layouts share by name: the median
pixel distance over those the model detects (confidence ≥ ``conf_gate``) and the reference has.
The comparison uses the body joints (:data:`mvbench.people._body.MATCH_JOINTS`: head, shoulders,
elbows, wrists, hips, knees, ankles; all joints of a layout without them): a hand's 20 finger
joints would outvote the body. A person is a candidate if that distance is below ``gate_rel``
of the subject's projected size (the diagonal of its joints' box), at least ``gate_min_px``, and
at least ``near_share`` of its compared joints (and ``min_joints``) lie within ``near_rel`` of
that size of the subject's same joints; the candidate with the most such joints is the subject
(ties: the nearer). Counting same-named joints near their place is what tells a caregiver leaning
over the infant (its body over the infant's in the image, each joint far from the infant's same
joint) from the infant half hidden under it. Over the frames whose
subject projects into the image (≥ ``min_joints`` joints), :class:`MatchCounts` counts those with
no such person (the subject missed) and those where the model's best-scoring person (highest mean
confidence) is not the subject (identity errors).
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
from jaxtyping import Float, Int


@dataclasses.dataclass(frozen=True)
class MatchParams:
    """Attributes: conf_gate (model joints used), gate_rel and gate_min_px (the match gate),
    min_joints (joints a comparison needs, and near their place), near_rel (the radius of "near",
    relative to the subject's projected size; at least ``gate_min_px``), near_share (the share of
    a candidate's compared joints that must be near)."""

    conf_gate: float = 0.3
    gate_rel: float = 0.5
    gate_min_px: float = 20.0
    min_joints: int = 3
    near_rel: float = 0.3
    near_share: float = 0.5


@dataclasses.dataclass
class MatchCounts:
    """Camera-frames of one model: ``in_view`` (the subject projects into the image), ``detected``
    (in view and the model found someone), ``missed`` (in view and none of the model's people is
    the subject) and ``identity_errors`` (in view, and the model's best-scoring person is not the
    subject: another person scored higher, or the model found only another person)."""

    in_view: int = 0
    detected: int = 0
    missed: int = 0
    identity_errors: int = 0

    def add(self, other: "MatchCounts") -> "MatchCounts":
        return MatchCounts(*(a + b for a, b in zip(dataclasses.astuple(self), dataclasses.astuple(other))))

    @classmethod
    def of(cls, slot: np.ndarray, top: np.ndarray, in_view: np.ndarray) -> "MatchCounts":
        """Counts from per-frame ``slot`` (the subject's, −1 none), ``top`` (the best-scoring, −1
        nobody) and ``in_view`` (bool)."""
        has = top >= 0
        return cls(
            in_view=int(in_view.sum()),
            detected=int((in_view & has).sum()),
            missed=int((in_view & (slot < 0)).sum()),
            identity_errors=int((in_view & has & (top != slot)).sum()),
        )


def best_scoring(people: Float[np.ndarray, "frames people joints 3"]) -> Int[np.ndarray, " frames"]:
    """``[T]`` the slot with the highest mean confidence (missing joints count 0; −1: nobody)."""
    conf = np.nan_to_num(np.asarray(people)[..., 2]).mean(-1)  # [T, P]
    present = (np.nan_to_num(np.asarray(people)[..., 2]) > 0).any(-1)
    conf = np.where(present, conf, -1.0)
    return np.where(present.any(-1), conf.argmax(-1), -1)


def match_subject(
    people: Float[np.ndarray, "frames people jm 3"],
    subject_px: Float[np.ndarray, "frames jm 2"],
    image_size: tuple[int, int],
    params: MatchParams = MatchParams(),
    joints: Int[np.ndarray, " a"] | None = None,
) -> tuple[Int[np.ndarray, " frames"], np.ndarray]:
    """The slot of the subject in each frame of one camera.

    Args:
        people: ``[T, P, Jm, 3]`` the model's people (x px, y px, confidence; NaN-padded).
        subject_px: ``[T, Jm, 2]`` the subject's reference projected into the camera, in the
            model's joints (NaN where the reference has no such joint or no point).
        image_size: ``(w, h)`` px: a reference joint counts as in view inside it.
        joints: the joints compared (default: all); :func:`mvbench.people._body.match_joints` of
            the model's layout is what evaluate passes.

    Returns:
        ``(slot [T]`` int (−1: the subject is not among the model's people), ``in_view [T]`` bool:
        the subject projects into the image with ≥ ``min_joints`` joints).
    """
    k = np.asarray(people, dtype=np.float64)
    ref = np.asarray(subject_px, dtype=np.float64)
    if joints is not None:
        k, ref = np.take(k, joints, axis=2), np.take(ref, joints, axis=1)
    w, h = image_size
    with np.errstate(invalid="ignore"):
        inside = (
            np.isfinite(ref).all(-1)
            & (ref[..., 0] >= 0)
            & (ref[..., 0] <= w - 1)
            & (ref[..., 1] >= 0)
            & (ref[..., 1] <= h - 1)
        )
    in_view = inside.sum(-1) >= params.min_joints  # [T]
    ok = (
        np.isfinite(ref).all(-1)[:, None]
        & (np.nan_to_num(k[..., 2]) >= params.conf_gate)
        & np.isfinite(k[..., :2]).all(-1)
    )
    d = np.linalg.norm(np.where(ok[..., None], k[..., :2] - ref[:, None], np.nan), axis=-1)  # [T, P, Jm]
    n = ok.sum(-1)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # people with too few joints: all-NaN rows
        d = np.where(n[..., None] >= params.min_joints, d, np.nan)
        med = np.nanmedian(np.where(ok, d, np.nan), axis=-1) if d.size else np.zeros(n.shape)
        lo, hi = (
            np.nanmin(np.where(np.isfinite(ref), ref, np.inf), 1),
            np.nanmax(np.where(np.isfinite(ref), ref, -np.inf), 1),
        )
    diag = np.hypot(*(hi - lo).T) if len(ref) else np.zeros(0)
    gate = np.maximum(params.gate_rel * np.where(np.isfinite(diag), diag, 0.0), params.gate_min_px)
    med = np.where(np.isfinite(med), med, np.inf)
    radius = np.maximum(params.near_rel * np.where(np.isfinite(diag), diag, 0.0), params.gate_min_px)
    near = (np.where(ok, d, np.inf) < radius[:, None, None]).sum(-1)  # [T, P]
    candidate = (med < gate[:, None]) & (near >= np.maximum(params.min_joints, params.near_share * n))
    with np.errstate(invalid="ignore"):
        rank = np.where(candidate, near - med / (med + 1.0), -np.inf)  # most near joints, then the nearer
    slot = np.argmax(rank, axis=-1) if rank.shape[-1] else np.zeros(len(rank), np.int64)
    matched = candidate.any(-1) if rank.shape[-1] else np.zeros(len(rank), bool)
    return np.where(matched, slot, -1), in_view
