"""The synthetic cohort's configuration."""

from __future__ import annotations

import dataclasses

from mvbench.errors import InputError


@dataclasses.dataclass(frozen=True)
class SynthConfig:
    """What :func:`mvbench.synth.write_cohort` generates.

    Attributes:
        subjects: held-out infants, each filmed by the multi-camera rig.
        train_subjects: training infants, each filmed by one camera (``sapiens`` source only).
        sessions_per_subject, recordings_per_session: per infant.
        frames: frames per recording; fps: frame rate.
        cameras: cameras in the held-out rig (``cam01`` …).
        image_size: ``(width, height)`` px.
        seed: everything is a deterministic function of it.
        noise_px: Sapiens-like pixel noise std (visible points; occluded points get 2.5×).
        outlier_rate: fraction of Sapiens detections that are gross outliers.
        drop_rate: fraction of dropped Sapiens detections.
        model_bias_mm: size of the simulated monocular model's per-joint bias.
        start_date: ISO date of the first session.
        keypoint_form: ``"packed"`` (:func:`mvbench.write_keypoints` ``packed=True``: coordinates
            on a 1/64 px grid, confidences as 16-bit codes, entropy-coded: ~5 bytes per
            synthetic 2D keypoint) or ``"plain"`` (``np.savez`` as users write them, 12 bytes, exact).
        caregiver: the share of held-out recordings with a caregiver in view (each recording's own
            draw decides; 0 none, 1 all); training recordings never have one. Written to
            ``cohort.toml`` only when > 0, so a caregiver-free cohort's files stay as they were.
    """

    subjects: int = 6
    train_subjects: int = 8
    sessions_per_subject: int = 1
    recordings_per_session: int = 2
    frames: int = 600
    fps: float = 30.0
    cameras: int = 8
    image_size: tuple[int, int] = (1920, 1080)
    seed: int = 0
    noise_px: float = 2.0
    outlier_rate: float = 0.04
    drop_rate: float = 0.03
    model_bias_mm: float = 12.0
    start_date: str = "2024-03-04"
    keypoint_form: str = "packed"
    caregiver: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))
        checks = [
            (self.subjects >= 0 and self.train_subjects >= 0, "subject counts must be >= 0"),
            (self.subjects + self.train_subjects >= 1, "at least one subject is needed"),
            (self.sessions_per_subject >= 1, "sessions per subject must be >= 1"),
            (self.recordings_per_session >= 1, "recordings per session must be >= 1"),
            (self.frames >= 1, "frames must be >= 1"),
            (self.fps > 0, "fps must be > 0"),
            (1 <= self.cameras <= 99, "cameras must be between 1 and 99"),
            (min(self.image_size) >= 64, "image size must be at least 64 px each way"),
            (self.seed >= 0, "seed must be >= 0"),
            (self.noise_px >= 0, "noise must be >= 0"),
            (0 <= self.outlier_rate <= 1 and 0 <= self.drop_rate <= 1, "rates must be within [0, 1]"),
            (self.keypoint_form in ("packed", "plain"), "keypoint_form must be 'packed' or 'plain'"),
            (0 <= self.caregiver <= 1, "the caregiver share must be within [0, 1]"),
        ]
        for ok, problem in checks:
            if not ok:
                raise InputError(None, f"synthetic cohort: {problem}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["image_size"] = list(self.image_size)
        if not self.caregiver:
            del d["caregiver"]
        return d
