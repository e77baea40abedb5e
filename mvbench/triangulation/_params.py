"""``TriangulationParams``: how a triangulation is made, as one frozen value with its defaults.

Every default of the triangulation's settings is written here once; the evaluation's parameters
(:class:`mvbench.evaluate.reference.ReferenceParams`, :class:`mvbench.evaluate.score.ScoreParams`)
and the functions with a ``conf_gate`` take theirs from this class.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
from jaxtyping import Float

METHODS = ("robust", "dlt")
SOLVES = ("homogeneous", "inhomogeneous")
SIGMA_PX_K = 8.0  # adaptive pixel scale: σ_c = max(floor, k · robust per-axis scale of camera c's residuals)
SIGMA_PX_FLOOR = 3.0

_META_KEYS = ("method", "sigma_mm", "conf_gate", "refine", "sigma_px", "refine_iters", "solve")


@dataclasses.dataclass(frozen=True)
class TriangulationParams:
    """The method and settings of :func:`mvbench.triangulation.triangulate`.

    Attributes:
        method: ``"robust"`` (the published method) or ``"dlt"`` (confidence-weighted DLT).
        sigma_mm: σ of the robust pair weighting, mm.
        conf_gate: detections with lower confidence are removed before triangulating.
        refine: the opt-in pixel refinement after the published method (robust only).
        sigma_px: a fixed σ of the refinement for every camera, px (``None``: adaptive per camera).
        refine_iters: refinement rounds.
        solve: ``"homogeneous"`` (the published DLT) or ``"inhomogeneous"``.

    Example:
        >>> TriangulationParams().describe()
        'robust published (σ 150 mm, gate 0.5, homogeneous DLT)'
        >>> TriangulationParams(method="dlt", conf_gate=0.3).describe()
        'confidence-weighted DLT (gate 0.3, homogeneous DLT)'
    """

    method: str = "robust"
    sigma_mm: float = 150.0
    conf_gate: float = 0.5
    refine: bool = False
    sigma_px: float | None = None
    refine_iters: int = 2
    solve: str = "homogeneous"

    @property
    def refines(self) -> bool:
        """Whether the pixel refinement is asked for (``refine`` with the robust method)."""
        return self.method == "robust" and bool(self.refine)

    def describe(self) -> str:
        """One line naming the method and every setting it reads, for every output that depends on it."""
        if self.method == "dlt":
            return f"confidence-weighted DLT (gate {self.conf_gate:g}, {self.solve} DLT)"
        base = f"σ {self.sigma_mm:g} mm, gate {self.conf_gate:g}, {self.solve} DLT"
        if not self.refine:
            return f"robust published ({base})"
        scale = (
            f"σ_px {self.sigma_px:g} px fixed"
            if self.sigma_px is not None
            else f"σ_px adaptive per camera (k {SIGMA_PX_K:g}, floor {SIGMA_PX_FLOOR:g} px)"
        )
        return f"robust + pixel refinement ({base}; {scale}, {self.refine_iters} rounds)"

    def to_meta(self, sigma_px: Float[np.ndarray, " cams"]) -> dict[str, Any]:
        """The members of a triangulation file that say how it was made (``docs/formats.md``), in
        the file's order: ``method``, ``sigma_mm``, ``conf_gate``, ``refine`` (whether the refinement
        ran), ``sigma_px``, ``refine_iters`` (0 without the refinement) and ``solve``.

        Args:
            sigma_px: ``[C]`` the pixel scale the refinement used per camera
                (:attr:`~mvbench.triangulation.Triangulation.sigma_px`; NaN without the refinement).
        """
        refined = self.refines
        return dict(
            method=str(self.method),
            sigma_mm=float(self.sigma_mm),
            conf_gate=float(self.conf_gate),
            refine=refined,
            sigma_px=np.asarray(sigma_px, dtype=np.float64),
            refine_iters=int(self.refine_iters) if refined else 0,
            solve=str(self.solve),
        )

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any]) -> TriangulationParams:
        """The settings a triangulation file was made with (``meta`` as
        :func:`~mvbench.triangulation.read_triangulation` returns it, or :meth:`to_meta`'s dict).

        Settings that had no effect are not recorded and come back as their defaults (``sigma_px``
        and ``refine_iters`` without the refinement). A fixed ``sigma_px`` is told from an adaptive
        one by the file's ``settings`` line; without that line, equal finite scales in every
        camera are taken as fixed.

        Raises:
            ValueError: a member of :meth:`to_meta` is missing.
        """
        missing = [k for k in _META_KEYS if k not in meta]
        if missing:
            raise ValueError(f"no {', '.join(missing)} among the triangulation's metadata")
        common = dict(
            method=str(meta["method"]),
            sigma_mm=float(meta["sigma_mm"]),
            conf_gate=float(meta["conf_gate"]),
            solve=str(meta["solve"]),
        )
        if not bool(meta["refine"]):
            return cls(**common)
        adaptive = cls(**common, refine=True, refine_iters=int(meta["refine_iters"]))
        scales = np.asarray(meta["sigma_px"], dtype=np.float64).ravel()
        if not (scales.size and np.isfinite(scales).all() and np.all(scales == scales[0])):
            return adaptive
        fixed = dataclasses.replace(adaptive, sigma_px=float(scales[0]))
        settings = meta.get("settings")
        return adaptive if settings is not None and not str(settings).startswith(fixed.describe()) else fixed
