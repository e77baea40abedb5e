"""What several test modules share: synthetic rigs and detections, slow obvious references
(oracles) the compiled code is checked against, and small file builders.

Test fixtures live here, not in the library (``tests/models_util.py`` holds the test-built ONNX
models, ``tests/faults_util.py`` the fault tests' cohort and CLI helpers).
"""

from __future__ import annotations

import importlib.util
import itertools
from pathlib import Path

import cv2
import numpy as np

from mvbench import write_rig
from mvbench.synth.rig import ring_rig
from mvbench.triangulation import triangulate

# ---- rigs and detections -----------------------------------------------------------------------

STRONG_DIST = (-0.32, 0.11, 0.002, -0.0015, -0.015)


def make_rig(C, seed=0, dist=STRONG_DIST, radius=3000.0):
    """C cameras on a ring around the origin, looking at it, with lens distortion."""
    return ring_rig(C, seed, dist, radius, elevation=(0.4, 0.9), fy_ratio=1.002)


def observe(rig, X, noise_px=0.0, seed=1, conf=1.0):
    """``[C, *S, 3]`` detections of world points ``X [*S, 3]`` mm: their projections (plus N(0, noise_px)
    px noise) with confidence ``conf``."""
    rng = np.random.default_rng(seed)
    px = rig.project(X)
    px = px + rng.normal(0, noise_px, px.shape) if noise_px else px
    return np.concatenate([px, np.full(px.shape[:-1] + (1,), conf)], axis=-1)


def add_outliers(kp, frac=0.05, seed=2):
    """Gross outliers (30–150 px) given mid confidence (0.5–0.75); inliers get 0.6–1.0."""
    rng = np.random.default_rng(seed)
    kp = kp.copy()
    out = rng.random(kp.shape[:-1]) < frac
    shift = rng.uniform(30, 150, kp.shape[:-1] + (2,)) * rng.choice([-1, 1], kp.shape[:-1] + (2,))
    kp[..., :2] += out[..., None] * shift
    kp[..., 2] = np.where(out, rng.uniform(0.5, 0.75, out.shape), rng.uniform(0.6, 1.0, out.shape))
    return kp, out


def err3d(tri, X):
    """``[*S]`` mm: each triangulated point's distance from the truth."""
    return np.linalg.norm(tri.points - X, axis=-1)


# ---- references written the slow, obvious way (oracles) -----------------------------------------


def reference_published(rig, kp, sigma_mm=150.0, gate=0.5):
    """Per-point loops: pairs → Weiszfeld → median pair weight per camera → weighted DLT.

    Undistortion through OpenCV (iterated to convergence); each DLT is the homogeneous one of the
    lab's code and aniposelib: the smallest right singular vector (``np.linalg.svd``) of the rows
    x·P₃ − P₁, y·P₃ − P₂ of [R | t] (world mm) multiplied by the weights.
    """
    C, N = kp.shape[:2]
    xy = np.full((C, N, 2), np.nan)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    for c, cam in enumerate(rig.cameras):
        src = np.ascontiguousarray(np.nan_to_num(kp[c, :, :2]).reshape(-1, 1, 2))
        und = cv2.undistortPoints(src, cam.K, cam.dist, R=None, P=None, criteria=crit)
        xy[c] = und.reshape(-1, 2)

    def dlt(cams, obs, w):
        A = []
        for c, (x, y), wc in zip(cams, obs, w):
            P = np.hstack([rig.cameras[c].R, rig.cameras[c].t[:, None]])
            A += [wc * (x * P[2] - P[0]), wc * (y * P[2] - P[1])]
        v = np.linalg.svd(np.array(A))[2][-1]
        return v[:3] / v[3]

    out = np.full((N, 3), np.nan)
    weights = np.zeros((C, N))
    for n in range(N):
        cams = [c for c in range(C) if np.isfinite(kp[c, n, :3]).all() and kp[c, n, 2] >= gate]
        if len(cams) < 2:
            continue
        pairs = list(itertools.combinations(cams, 2))
        pts = np.array([dlt(p, xy[list(p), n], [1.0, 1.0]) for p in pairs])
        y = pts.mean(axis=0)
        for _ in range(100):
            d = np.maximum(np.linalg.norm(pts - y, axis=1), 1e-9)
            y_new = (pts / d[:, None]).sum(0) / (1 / d).sum()
            step = np.linalg.norm(y_new - y)
            y = y_new
            if step < 1e-2:
                break
        wp = np.exp(-((np.linalg.norm(pts - y, axis=1) / sigma_mm) ** 2))
        w = [np.median([wp[k] for k, p in enumerate(pairs) if c in p]) for c in cams]
        out[n] = dlt(cams, xy[cams, n], w)
        weights[cams, n] = w
    return out, weights


def triangulate_weighted(rig, keypoints, weights, solve="homogeneous"):
    """Weighted DLT with caller-given weights ``[C, *S]`` (e.g. an oracle that zeroes the known
    outliers): ``triangulate(method="dlt")`` with the weights as the confidences, gated at the
    smallest positive weight, so every detection with weight > 0 (and finite coordinates) is used
    with that weight and the others are removed."""
    kp = np.array(keypoints, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64).reshape(kp.shape[:-1])
    kp[..., 2] = np.where(w > 0, w, 0.0)
    positive = w[w > 0]
    gate = float(positive.min()) if positive.size else 1.0
    return triangulate(rig, kp, method="dlt", conf_gate=gate, solve=solve)


def umeyama_svd(src, dst, valid=None):
    """:func:`mvbench.metrics.umeyama`'s fit by numpy's batched 3 × 3 SVD with Umeyama's reflection
    correction (the reference the closed form is compared against): ``(scale [...], R [..., 3, 3],
    t [..., 3])``, NaN for fewer than 3 valid pairs or a degenerate source."""
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    ok = np.isfinite(src).all(-1) & np.isfinite(dst).all(-1)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool)
    m = ok[..., None].astype(np.float64)
    n = m.sum(axis=-2)  # [..., 1]
    s0, d0 = np.where(ok[..., None], src, 0.0), np.where(ok[..., None], dst, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mu_s = s0.sum(-2) / n
        mu_d = d0.sum(-2) / n
        xs = (s0 - mu_s[..., None, :]) * m
        xd = (d0 - mu_d[..., None, :]) * m
        var_s = np.sum(xs * xs, axis=(-2, -1)) / n[..., 0]
        cov = np.einsum("...ni,...nj->...ij", xd, xs) / n[..., None]
    bad = (n[..., 0] < 3) | ~(var_s > 0) | ~np.isfinite(cov).all((-2, -1))
    cov = np.where(bad[..., None, None], np.eye(3), cov)
    U, D, Vt = np.linalg.svd(cov)
    sign = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    sign = np.where(sign == 0, 1.0, sign)
    S = np.ones(D.shape)
    S[..., 2] = sign
    R = np.einsum("...ij,...j,...jk->...ik", U, S, Vt)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.sum(D * S, axis=-1) / var_s
    t = mu_d - scale[..., None] * np.einsum("...ij,...j->...i", R, mu_s)
    scale = np.where(bad, np.nan, scale)
    R = np.where(bad[..., None, None], np.nan, R)
    t = np.where(bad[..., None], np.nan, t)
    return scale, R, t


# ---- MHR, in numpy ------------------------------------------------------------------------------


def _qmul(a, b):
    """Hamilton product of (x, y, z, w) quaternions."""
    av, aw, bv, bw = a[:3], a[3], b[:3], b[3]
    return np.concatenate([aw * bv + bw * av + np.cross(av, bv), [aw * bw - av @ bv]])


def _qaxis(axis, angle):
    return np.concatenate([np.sin(angle / 2) * np.asarray(axis, float), [np.cos(angle / 2)]])


def _qrot(q, v):
    qv = np.concatenate([v, [0.0]])
    conj = np.concatenate([-q[:3], [q[3]]])
    return _qmul(_qmul(q, qv), conj)[:3]


def _qmat(q):
    return np.stack([_qrot(q, e) for e in np.eye(3)], 1)


def mhr_reference_forward(a: dict, identity, model_params, expression, correctives=True):
    """Numpy MHR, written from the official ``mhr`` package and ``pymomentum.torch.character`` (read, not
    copied): quaternion composition for the skeleton, 4 × 4 homogeneous matrices for skinning, a dense
    corrective matrix and a Python loop over joints. Returns vertices [V,3] and joints [J,3], cm."""
    J = len(a["parents"])
    jp = (a["parameter_transform"].astype(float) @ model_params).reshape(J, 7)
    gq, gt, gs = [None] * J, [None] * J, [None] * J
    for j in range(J):
        x, y, z = jp[j, 3:6]
        qe = _qmul(_qaxis([0, 0, 1], z), _qmul(_qaxis([0, 1, 0], y), _qaxis([1, 0, 0], x)))
        pre = a["joint_prerotations"][j].astype(float)
        ql = _qmul(pre / np.linalg.norm(pre), qe)
        tl = jp[j, :3] + a["joint_offsets"][j]
        sl = 2.0 ** jp[j, 6]
        p = a["parents"][j]
        if p < 0:
            gq[j], gt[j], gs[j] = ql, tl, sl
        else:
            gq[j] = _qmul(gq[p], ql)
            gt[j] = gt[p] + gs[p] * _qrot(gq[p], tl)
            gs[j] = gs[p] * sl
    rest = (
        a["base_shape"]
        + np.tensordot(identity, a["identity_basis"], 1)
        + np.tensordot(expression, a["expression_basis"], 1)
    )
    if correctives and "corr_components" in a:
        feats = []
        for j in range(2, J):
            x, y, z = jp[j, 3:6]
            cx, cy, cz, sx, sy, sz = np.cos(x), np.cos(y), np.cos(z), np.sin(x), np.sin(y), np.sin(z)
            # batch6DFromXYZ's first two columns, minus the identity's
            feats += [cy * cz - 1, cy * sz, -sy, -cx * sz + sx * sy * cz, cx * cz + sx * sy * sz - 1, sx * cy]
        feats = np.asarray(feats)
        H = a["corr_components"].shape[0]
        W = np.zeros((H, 6 * (J - 2)))
        W[a["corr_indices"][0], a["corr_indices"][1]] = a["corr_weights"]
        hidden = np.maximum(W @ feats, 0.0)
        lin = a["corr_components"].reshape(H, -1).T  # torch Linear weight [V·3, H]
        rest = rest + (lin @ hidden).reshape(-1, 3)
    M = []
    for j in range(J):
        G = np.eye(4)
        G[:3, :3], G[:3, 3] = gs[j] * _qmat(gq[j]), gt[j]
        ib = a["inverse_bind_pose"][j].astype(float)
        B = np.eye(4)
        B[:3, :3], B[:3, 3] = ib[7] * _qmat(ib[3:7] / np.linalg.norm(ib[3:7])), ib[:3]
        M.append(G @ B)
    M = np.stack(M)
    hom = np.concatenate([rest, np.ones((len(rest), 1))], 1)
    verts = np.zeros_like(rest)
    for k in range(a["skin_indices"].shape[1]):
        Mk = M[a["skin_indices"][:, k]]
        verts += a["skin_weights"][:, k, None] * np.einsum("vab,vb->va", Mk, hom)[:, :3]
    return verts, np.stack(gt)


# ---- files ------------------------------------------------------------------------------------


def random_pinhole(rng, n_dist=8, skew=0.0):
    """K and a distortion with every term (k1 k2 p1 p2 k3 k4 k5 k6) that stays monotonic in view."""
    fx = rng.uniform(1100, 1600)
    K = np.array(
        [
            [fx, skew, rng.uniform(930, 990)],
            [0, fx * rng.uniform(0.99, 1.01), rng.uniform(520, 560)],
            [0, 0, 1],
        ]
    )
    dist = np.array(
        [
            rng.uniform(-0.3, -0.1),
            rng.uniform(0.05, 0.15),
            rng.uniform(-1e-3, 1e-3),
            rng.uniform(-1e-3, 1e-3),
            rng.uniform(-0.02, 0.02),
            rng.uniform(-0.05, 0.05),
            rng.uniform(-0.02, 0.02),
            rng.uniform(-0.01, 0.01),
        ]
    )[:n_dist]
    return K, dist


def write_session(root, rig, X, frames_per_cam=None, layout="coco17"):
    """A one-recording session on disk with noise-free keypoints of world points X [T, J, 3]."""
    from mvbench.keypoints import KeypointSet, write_keypoints

    sess = root / "infant01" / "s1"
    sess.mkdir(parents=True)
    (sess / "session.toml").write_text(
        'subject = "infant01"\nsession = "s1"\ndate = "2026-01-02"\nfps = 29.0\n'
        f"cameras = {rig.names!r}\n".replace("'", '"')
    )
    write_rig(rig, sess / "calibration.toml")
    kp = observe(rig, X, conf=0.9).astype(np.float32)
    T = X.shape[0]
    for c, name in enumerate(rig.names):
        keep = np.arange(T) if frames_per_cam is None else frames_per_cam[c]
        write_keypoints(
            sess / "rec01" / "keypoints" / "sapiens" / f"{name}.npz",
            KeypointSet(kp[c, keep], np.arange(T, dtype=np.int64)[keep] * 5, layout),
        )
    return sess


def run_cli(args):
    """``mvbench`` in process: the exit code of ``mvbench.cli.main(args)``."""
    from mvbench.cli import main

    return main(args)


def read_frames(path):
    """Every frame of a video, as OpenCV decodes it (BGR)."""
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    return frames


def pose2sim_demo() -> Path:
    """The installed Pose2Sim 0.4.15 package's ``Demo`` folder (skips the test without it)."""
    import pytest  # here: the benchmarks import this module without pytest

    spec = importlib.util.find_spec("Pose2Sim")  # located, not imported (its dependencies are heavy)
    demo = (
        Path(spec.submodule_search_locations[0]) / "Demo"
        if spec and spec.submodule_search_locations
        else None
    )
    if demo is None or not (demo / "pose").is_dir():
        pytest.skip("needs the Pose2Sim demo trial: pip install --no-deps pose2sim==0.4.15")
    return demo


def rewrite_npz(path, **changes):
    """Rewrite the ``.npz`` at ``path`` with its arrays ``changes`` replaced (None: removed)."""
    arrays = npz_arrays(path)
    arrays.update(changes)
    with open(path, "wb") as fh:
        np.savez(fh, **{k: v for k, v in arrays.items() if v is not None})


def npz_arrays(path):
    """Every array of the ``.npz`` at ``path``, read into memory."""
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


KEYPOINT_FAULTS = {
    # name: (change builder: path → arrays for rewrite_npz, the phrase its validation error contains)
    "int16": (
        lambda p: dict(keypoints=np.nan_to_num(npz_arrays(p)["keypoints"]).astype(np.int16)),
        "'keypoints' has dtype int16",
    ),
    "strings": (lambda p: dict(keypoints=npz_arrays(p)["keypoints"].astype(str)), "'keypoints' has dtype <U"),
    "complex": (
        lambda p: dict(keypoints=npz_arrays(p)["keypoints"].astype(np.complex64)),
        "'keypoints' has dtype complex64",
    ),
    "fractional_frames": (
        lambda p: dict(frame_index=npz_arrays(p)["frame_index"] + 0.5),
        "non-integer frame number",
    ),
    "zero_frames": (
        lambda p: dict(frame_index=np.zeros_like(npz_arrays(p)["frame_index"])),
        "not strictly increasing",
    ),
    "nan_confidence": (
        lambda p: dict(keypoints=_with_entry(npz_arrays(p)["keypoints"], (0, 0, 2), np.nan)),
        "NaN confidence on 1 detection(s) with finite x/y",
    ),
    "confidence_5": (
        lambda p: dict(keypoints=_with_entry(npz_arrays(p)["keypoints"], (0, 0, 2), 5.0)),
        "confidence outside [0, 1]",
    ),
    "layout_number": (lambda p: dict(layout=np.array(308)), "'layout' must be one string"),
    "negative_frame": (lambda p: dict(frame_index=npz_arrays(p)["frame_index"] - 5), "negative frame number"),
}


def _with_entry(a, idx, v):
    a = a.copy()
    if not np.isfinite(a[idx[:2]][:2]).all():
        a[idx[0], idx[1], :2] = 100.0
    a[idx] = v
    return a
