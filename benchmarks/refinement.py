"""The adaptive pixel refinement on synthetic rigs with known truth (issue 18's three cases).

8-camera ring rig (the triangulation benchmark's), 1 px Gaussian noise, points ~N(0, 300 mm):
(a) 5 % gross outliers (20–200 px, mid confidence); (b) two of the eight cameras' calibrations
rotated by 0.3° and 0.5° about their own centres (≈ 10–20 px of bias), no outliers; (c) both. For
each: the mean 3D error to the truth of the published method, of the refinement with the adaptive
per-camera scale (default when ``refine=True``), of the old fixed σ_px = 10 px, and of an oracle
weighted DLT (told the outliers; with the biased cameras kept, as the published method keeps
them); plus the mean final weight of the biased cameras. Usage: ``python benchmarks/refinement.py
[--points 20000]`` (prints Markdown).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import numpy as np  # noqa: E402

from mvbench import Rig  # noqa: E402
from mvbench.rotations import rotvec_to_matrix  # noqa: E402
from mvbench.triangulation import triangulate  # noqa: E402
from triangulation import make_data, make_rig  # noqa: E402  (benchmarks/triangulation.py)

# the oracle DLT is a test reference (tests/helpers.py), not library API: benchmarks run from a clone
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from helpers import triangulate_weighted  # noqa: E402

BIASED = (2, 5)  # the two cameras whose calibration is off in cases (b) and (c)
ANGLES_DEG = (0.3, 0.5)


def make_case(n_points: int, outliers: bool, biased: bool, seed: int = 1):
    """``(calibrated_rig, truth X [N, 3], kp [C, N, 3], outlier mask [C, N])``: detections come from
    the true rig (the triangulation benchmark's rig and data); the returned rig has cameras
    ``BIASED`` turned by ``ANGLES_DEG`` about their own centres when ``biased``."""
    true = make_rig()
    X, kp, out = make_data(true, n_points, outliers, seed)
    cams = list(true.cameras)
    if biased:
        rng = np.random.default_rng(seed + 100)
        for c, deg in zip(BIASED, ANGLES_DEG):
            axis = rng.normal(size=3)
            axis[2] = 0.0  # about an image axis: a shift, not a roll about the optical axis
            dR = rotvec_to_matrix(np.deg2rad(deg) * axis / np.linalg.norm(axis))
            cams[c] = cams[c].replace(R=dR @ cams[c].R, t=dR @ cams[c].t)
    return Rig(cams), X, kp, out


def bias_px(rig_true, rig, X):
    """Mean image shift of the cameras between the true and the calibrated rig, px ``[C]``."""
    return np.linalg.norm(rig.project(X) - rig_true.project(X), axis=-1).mean(axis=1)


def run_case(n_points: int, outliers: bool, biased: bool) -> dict:
    rig, X, kp, out = make_case(n_points, outliers, biased)
    rows = {}
    for name, kw in (
        ("published (default)", dict()),
        ("refine, adaptive σ_px", dict(refine=True)),
        ("refine, fixed σ_px = 10", dict(refine=True, sigma_px=10.0)),
    ):
        tri = triangulate(rig, kp, **kw)
        rows[name] = (
            np.nanmean(np.linalg.norm(tri.points - X, axis=-1)),
            tri.weights[list(BIASED)].mean(),
            np.delete(tri.weights, list(BIASED), axis=0).mean(),
        )
    tri = triangulate_weighted(rig, kp, (~out).astype(float))
    rows["oracle DLT (told the outliers)"] = (np.nanmean(np.linalg.norm(tri.points - X, axis=-1)), 1.0, 1.0)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=20000)
    args = ap.parse_args(argv)
    true, X, _, _ = make_case(2000, False, False)
    rig_b, *_ = make_case(2000, False, True)
    shift = bias_px(true, rig_b, X)
    print(
        f"{args.points} points × 8 cameras, 1 px noise; biased cameras {BIASED} shifted by "
        f"{shift[BIASED[0]]:.1f} and {shift[BIASED[1]]:.1f} px on average\n"
    )
    print(
        "| case | method | mean 3D error (mm) | × oracle | × published | mean weight, biased cams | other cams |"
    )
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for label, outliers, biased in (
        ("(a) 5 % outliers", True, False),
        ("(b) 2 cams 0.3°/0.5° off", False, True),
        ("(c) both", True, True),
    ):
        rows = run_case(args.points, outliers, biased)
        oracle = rows["oracle DLT (told the outliers)"][0]
        pub = rows["published (default)"][0]
        for name, (e, wb, wo) in rows.items():
            wcol = "—" if name.startswith("oracle") else f"{wb:.2f} | {wo:.2f}"
            print(
                f"| {label} | {name} | {e:.3f} | {e / oracle:.2f} | {e / pub:.2f} | {wcol} |"
                if not name.startswith("oracle")
                else f"| {label} | {name} | {e:.3f} | 1.00 | {e / pub:.2f} | — | — |"
            )


if __name__ == "__main__":
    main()
