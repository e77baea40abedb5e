"""ArUco markers as boards are printed and filmed: inverted prints, boards seen from behind, and
which dictionary a footage shows.

* **Inverted** prints (white markers on black) are found by OpenCV's ``detectInvertedMarker``
  while the print's polarity is not known; :func:`inverted` tells which polarity a find has (the
  marker's black border against the white square around it, or the reverse); once it is known,
  markers are detected in the negative image, where the print looks as usual.
* **From behind** (through the sheet, or in a mirror) every marker is mirrored. :func:`FilmedMarkers`
  detects a board's markers and their mirror images in one pass, with a dictionary of both
  (:func:`mirrored_dictionary`; mirror images too close to a marker to be told apart are left out);
  a frame of mirror images is detected again flipped left to right, where the board is seen from
  the front.
* :func:`dictionary_shown` names the predefined dictionary whose markers a footage shows.
"""

from __future__ import annotations

import functools
import threading

import cv2
import numpy as np

#: predefined dictionaries by family, smallest first (a smaller one is the start of the larger ones)
FAMILIES = {
    "4X4": ("DICT_4X4_50", "DICT_4X4_100", "DICT_4X4_250", "DICT_4X4_1000"),
    "5X5": ("DICT_5X5_50", "DICT_5X5_100", "DICT_5X5_250", "DICT_5X5_1000"),
    "6X6": ("DICT_6X6_50", "DICT_6X6_100", "DICT_6X6_250", "DICT_6X6_1000"),
    "7X7": ("DICT_7X7_50", "DICT_7X7_100", "DICT_7X7_250", "DICT_7X7_1000"),
    "ORIGINAL": ("DICT_ARUCO_ORIGINAL",),
    "APRILTAG_16h5": ("DICT_APRILTAG_16h5",),
    "APRILTAG_25h9": ("DICT_APRILTAG_25h9",),
    "APRILTAG_36h10": ("DICT_APRILTAG_36h10",),
    "APRILTAG_36h11": ("DICT_APRILTAG_36h11",),
    "ARUCO_MIP_36h12": ("DICT_ARUCO_MIP_36h12",),
}


MIN_MIRRORED = 2  # mirror images (and confirmations in the flipped image) that make a view "from behind"


def dictionary_id(name: str) -> int | None:
    """OpenCV's id of a predefined dictionary name (``DICT_APRILTAG_36h11`` has mixed case), or None."""
    dict_id = getattr(cv2.aruco, name, None)
    if not isinstance(dict_id, int):
        dict_id = getattr(cv2.aruco, name.upper(), None)
    return dict_id if isinstance(dict_id, int) else None


def _bits(d: cv2.aruco.Dictionary, n: int) -> np.ndarray:
    """``[n, s, s]`` bit grids of the first ``n`` markers of ``d``."""
    s = d.markerSize
    return np.stack([d.getBitsFromByteList(d.bytesList[i : i + 1], s) for i in range(n)]).astype(np.uint8)


@functools.lru_cache(maxsize=32)
def mirrored_dictionary(name: str, n: int, allowed_bits: int) -> cv2.aruco.Dictionary:
    """A dictionary of the first ``n`` markers of ``name`` (ids 0..n-1) followed by mirror images of
    them (ids n and up, which mark a find as a mirror image). A mirror image closer than
    ``2 * allowed_bits + 2`` bits to any marker (in any of its 4 turns) is left out, so that bit
    errors the detector corrects never swap a marker for a mirror image."""
    base = cv2.aruco.getPredefinedDictionary(dictionary_id(name))
    bits = _bits(base, n)
    mirror = bits[:, :, ::-1]
    turns = np.stack([np.rot90(bits, k, axes=(1, 2)) for k in range(4)], 1).reshape(n, 4, -1)  # [n, 4, s*s]
    dist = (mirror.reshape(n, 1, 1, -1) != turns[None]).sum(-1).min(-1)  # [mirror of k, marker j]
    of = np.where(dist.min(1) >= 2 * allowed_bits + 2)[0]
    extra = [cv2.aruco.Dictionary.getByteListFromBits(np.ascontiguousarray(mirror[k])) for k in of]
    byte_list = np.concatenate([base.bytesList[:n], *extra])
    return cv2.aruco.Dictionary(byte_list, base.markerSize, base.maxCorrectionBits)


class FilmedMarkers:
    """Detection of a board's markers as filmed: front or mirror images in one pass, and an inverted
    print either found as such (polarity not known yet: ``detectInvertedMarker``) or, once known,
    detected in the negative image, where the print looks as usual (the detector's best case).

    Args:
        name: the dictionary's name. n: the board's marker count.
    """

    def __init__(self, name: str, n: int):
        self.n = n
        self._params = {}
        for either in (False, True):
            p = cv2.aruco.DetectorParameters()
            p.detectInvertedMarker = either
            self._params[either] = p
        allowed = int(
            cv2.aruco.getPredefinedDictionary(dictionary_id(name)).maxCorrectionBits
            * self._params[True].errorCorrectionRate
        )
        self.dictionary = mirrored_dictionary(name, n, allowed)
        self._base = cv2.aruco.getPredefinedDictionary(dictionary_id(name))
        self.marker_bits = self._base.markerSize
        self._local = threading.local()

    def _detector(self, base: bool = False, either: bool = False) -> cv2.aruco.ArucoDetector:
        key = f"{'base' if base else 'both'}_{int(either)}"
        det = getattr(self._local, key, None)
        if det is None:  # one per thread: OpenCV detector objects are not documented as thread-safe
            det = cv2.aruco.ArucoDetector(self._base if base else self.dictionary, self._params[either])
            setattr(self._local, key, det)
        return det

    def refine(
        self, image: np.ndarray, board: cv2.aruco.CharucoBoard, corners: np.ndarray, ids: np.ndarray, rejected
    ) -> tuple[list, np.ndarray]:
        """``refineDetectedMarkers``: the markers the first pass missed, found among the rejected
        candidates where ``board``'s layout puts them; returns OpenCV's ``(corners, ids [M, 1])``."""
        mc = [np.ascontiguousarray(q.reshape(1, 4, 2)) for q in corners]
        mc, mi, _, _ = self._detector(base=True).refineDetectedMarkers(
            image, board, mc, ids.reshape(-1, 1), rejected
        )
        return list(mc), (np.zeros((0, 1), np.int32) if mi is None else mi)

    def detect(
        self, gray: np.ndarray, printed_inverted: bool | None = None
    ) -> tuple[np.ndarray, np.ndarray, tuple, np.ndarray, bool, bool]:
        """``(corners [M, 4, 2], ids [M], rejected, image, mirrored, inverted)``: the markers of the
        family (front or mirror images) with more finds, as the board's own markers in ``image`` — the
        frame as shown, its negative for an inverted print, flipped left to right when the board is
        seen from behind — with the rejected candidates in ``image`` (for ``refineDetectedMarkers``)
        and whether the print is inverted (``printed_inverted`` when given, else as the finds look).
        """
        either = printed_inverted is None
        frame = cv2.bitwise_not(gray) if printed_inverted else gray
        det = self._detector(either=either)
        corners, ids, rejected = det.detectMarkers(frame)
        if ids is None or not len(
            ids
        ):  # (either polarity finds a superset of one's: nothing here either way)
            none = np.zeros((0, 4, 2), np.float32), np.zeros(0, np.int32)
            return *none, rejected, frame, False, bool(printed_inverted)
        ids = ids.reshape(-1)
        c = _stack(corners)
        front = ids < self.n
        mirrored = False
        if (~front).sum() >= MIN_MIRRORED and (~front).sum() > front.sum():
            # seen from behind? The flipped image then shows the board from the front, every marker
            # in it (some have no mirror image in the dictionary): it must confirm the mirror images
            flipped = cv2.flip(frame, 1)
            again, again_ids, again_rejected = det.detectMarkers(flipped)
            keep = np.zeros(0, bool) if again_ids is None else again_ids.reshape(-1) < self.n
            if keep.sum() >= max(MIN_MIRRORED, (~front).sum() // 2):
                c, ids = _stack(again)[keep], again_ids.reshape(-1)[keep].astype(np.int32)
                rejected = again_rejected
                frame, mirrored = flipped, True
        if not mirrored:
            c, ids = c[front], ids[front].astype(np.int32)
        if either:
            # polarity not known yet: the finds tell this frame's, and the frame is detected again with
            # it, so that a frame's result does not depend on when the polarity was decided
            return self.detect(gray, inverted(frame, c, self.marker_bits))
        return c, ids, rejected, frame, mirrored, bool(printed_inverted)


def _stack(quads) -> np.ndarray:
    """OpenCV's tuple of ``[1, 4, 2]`` marker corners → ``[M, 4, 2]`` float32."""
    if not len(quads):
        return np.zeros((0, 4, 2), np.float32)
    return np.concatenate([np.asarray(q, np.float32).reshape(1, 4, 2) for q in quads])


def inverted(gray: np.ndarray, corners: np.ndarray, marker_bits: int) -> bool:
    """Whether markers (``[M, 4, 2]`` corners, in ``gray``) are printed inverted: their border
    cells brighter than the square just around them. Sampled a quarter cell inside and outside the
    middle of each edge."""
    if not len(corners):
        return False
    c = corners.astype(np.float64)
    mid = 0.5 * (c + np.roll(c, -1, axis=1))  # [M, 4, 2] edge midpoints
    centre = c.mean(1, keepdims=True)
    frac = 0.25 / (marker_bits + 2)  # a quarter of a cell, as a fraction of the centre → edge distance x2
    inner = mid + (centre - mid) * (2 * frac)
    outer = mid - (centre - mid) * (2 * frac)
    h, w = gray.shape

    def sample(p):
        x = np.clip(np.round(p[..., 0]).astype(int), 0, w - 1)
        y = np.clip(np.round(p[..., 1]).astype(int), 0, h - 1)
        return gray[y, x].astype(np.float64)

    return bool(np.median(sample(inner) - sample(outer)) > 0)


def dictionary_shown(
    frames: list[np.ndarray], exclude: str | None = None, min_markers: int = 3
) -> tuple[str, int, int] | None:
    """The predefined dictionary whose markers ``frames`` (grey images) show most, as
    ``(name, markers found, frames with markers)``: the smallest dictionary of the family holding every
    id found. Front and inverted prints count, mirror images do not. None when no family finds
    ``min_markers`` markers, or only ``exclude``'s family does."""
    params = cv2.aruco.DetectorParameters()
    params.detectInvertedMarker = True
    best = None
    for family, names in FAMILIES.items():
        det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(dictionary_id(names[-1])), params)
        ids = []
        hits = 0
        for g in frames:
            _, found, _ = det.detectMarkers(g)
            if found is not None and len(found):
                ids.extend(int(i) for i in found.ravel())
                hits += 1
        if len(ids) < min_markers:
            continue
        top = max(ids)
        sizes = [cv2.aruco.getPredefinedDictionary(dictionary_id(n)).bytesList.shape[0] for n in names]
        name = next(n for n, size in zip(names, sizes) if top < size)
        if exclude is not None and name in FAMILIES.get(_family(exclude), ()):
            continue
        if best is None or len(ids) > best[1]:
            best = (name, len(ids), hits)
    return best


def _family(name: str) -> str:
    for family, names in FAMILIES.items():
        if any(n.lower() == name.lower() for n in names):
            return family
    return ""
