"""Which frame comes next: the loader's sampling schedule, pure bookkeeping without any I/O.

The method's rules (paper §Methods, "The loader interleaves…"):

- ``interleave`` recordings are open at once and visited round-robin, so consecutive samples come
  from different recordings (and, where the cohort allows, different infants);
- within a recording, frames are taken at a fixed ``stride`` (``frame_index % stride == 0``) in short
  runs of ``run_length`` temporally adjacent sampled frames — a run is one block of consecutive
  strided frames of one camera; blocks are visited in a shuffled order, never twice per epoch;
- a recording that has contributed ``cap`` accepted frames (or run out of blocks) is set aside and
  its slot refilled from a shuffled queue; when every recording is set aside a new epoch starts.

All state (the RNG and every cursor) is plain JSON-able data: :meth:`Schedule.state_dict` /
:meth:`Schedule.load_state_dict` make a resumed run draw exactly the frames an uninterrupted one
would.
"""

from __future__ import annotations

import dataclasses
from typing import Iterable

import numpy as np

from mvbench import _digest


@dataclasses.dataclass(frozen=True)
class RecordingFrames:
    """The frames one recording offers to the loader.

    Attributes:
        key: recording id (``subject/session/recording``).
        subject: subject name (the unit of the train/validation split).
        frames: camera name → sorted ``[T]`` int frame indices available for that camera.
    """

    key: str
    subject: str
    frames: dict


def strided_blocks(frames: dict, stride: int, run_length: int) -> list[tuple[str, list[int]]]:
    """Cut each camera's strided frames into runs of ``run_length`` adjacent sampled frames.

    Returns:
        ``[(camera, [frame, ...]), ...]``; the last block of a camera may be shorter. Frames whose
        index is not a multiple of ``stride`` are never used; a gap in the strided sequence (a
        missing frame) starts a new block, so every block is temporally adjacent.
    """
    blocks = []
    for cam in sorted(frames):
        f = np.asarray(frames[cam], dtype=np.int64)
        f = np.unique(f[f % stride == 0])
        if f.size == 0:
            continue
        breaks = np.flatnonzero(np.diff(f) != stride) + 1
        for seg in np.split(f, breaks):
            for i in range(0, len(seg), run_length):
                blocks.append((cam, seg[i : i + run_length].tolist()))
    return blocks


def split_subjects(subjects: Iterable[str], val_fraction: float, seed: int) -> tuple[list[str], list[str]]:
    """Subject-level train/validation split, deterministic for a seed.

    ``max(1, round(val_fraction · n))`` subjects go to validation when there are at least two
    subjects and ``val_fraction > 0``; otherwise none. Order-independent: a subject's side depends
    only on its name and the seed.

    Returns:
        ``(train_subjects, val_subjects)``, each sorted.
    """
    subjects = sorted(set(subjects))
    if len(subjects) < 2 or val_fraction <= 0:
        return subjects, []
    n_val = min(len(subjects) - 1, max(1, int(round(val_fraction * len(subjects)))))
    val = sorted(sorted(subjects, key=lambda s: _digest.key(f"{seed}:{s}"))[:n_val])
    return [s for s in subjects if s not in val], val


class Schedule:
    """Round-robin over open recordings, strided runs within each, a per-recording cap.

    Args:
        recordings: the recordings to draw from (train side of the split).
        stride, run_length, cap, interleave: the loader rules (see module docstring).
        seed: RNG seed; the same seed gives the same sequence.
    """

    def __init__(
        self,
        recordings: list[RecordingFrames],
        stride: int,
        run_length: int,
        cap: int,
        interleave: int,
        seed: int,
    ):
        if not recordings:
            raise ValueError("no recordings to sample from")
        self.recordings = list(recordings)
        self.stride, self.run_length, self.cap = stride, run_length, cap
        self.interleave = interleave
        self._blocks = [strided_blocks(r.frames, stride, run_length) for r in self.recordings]
        if not any(self._blocks):
            raise ValueError(f"no frame with frame_index % {stride} == 0 in any recording")
        self._rng = np.random.default_rng(seed)
        self.epoch = -1
        self._new_epoch()

    # -- state --------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """JSON-able state: RNG, epoch, queue, open slots with their cursors, per-recording counts."""
        return dict(
            rng=self._rng.bit_generator.state,
            epoch=self.epoch,
            queue=list(self._queue),
            slots=[dict(s) for s in self._slots],
            turn=self._turn,
            count=list(self._count),
        )

    def load_state_dict(self, state: dict) -> None:
        self._rng.bit_generator.state = state["rng"]
        self.epoch = int(state["epoch"])
        self._queue = [int(i) for i in state["queue"]]
        self._slots = [
            dict(
                rec=int(s["rec"]),
                order=[int(b) for b in s["order"]],
                block=int(s["block"]),
                pos=int(s["pos"]),
            )
            for s in state["slots"]
        ]
        self._turn = int(state["turn"])
        self._count = [int(c) for c in state["count"]]

    # -- sampling -----------------------------------------------------------------------------
    def _new_epoch(self) -> None:
        self.epoch += 1
        self._count = [0] * len(self.recordings)
        self._queue = [int(i) for i in self._rng.permutation(len(self.recordings)) if self._blocks[i]]
        self._slots: list[dict] = []
        self._turn = 0
        while len(self._slots) < self.interleave and self._queue:
            self._open_next()

    def _open_next(self) -> None:
        """Open the first queued recording whose subject is not already open (else the first)."""
        open_subjects = {self.recordings[s["rec"]].subject for s in self._slots}
        pick = next(
            (k for k, r in enumerate(self._queue) if self.recordings[r].subject not in open_subjects), 0
        )
        rec = self._queue.pop(pick)
        order = [int(b) for b in self._rng.permutation(len(self._blocks[rec]))]
        self._slots.append(dict(rec=rec, order=order, block=0, pos=0))

    def _exhausted(self, slot: dict) -> bool:
        return self._count[slot["rec"]] >= self.cap or slot["block"] >= len(slot["order"])

    def next(self) -> tuple[int, str, int]:
        """The next frame to try: ``(recording position, camera, frame_index)``.

        Call :meth:`accept` afterwards if the frame passed the acceptance gate; only accepted
        frames count toward the cap.
        """
        while True:
            if not self._slots:
                self._new_epoch()
            self._turn %= len(self._slots)
            slot = self._slots[self._turn]
            if self._exhausted(slot):
                self._slots.pop(self._turn)
                if self._queue:
                    self._open_next()
                    self._slots.insert(self._turn, self._slots.pop())
                continue
            cam, frames = self._blocks[slot["rec"]][slot["order"][slot["block"]]]
            frame = frames[slot["pos"]]
            slot["pos"] += 1
            if slot["pos"] >= len(frames):
                slot["block"], slot["pos"] = slot["block"] + 1, 0
            self._turn += 1
            return slot["rec"], cam, int(frame)

    def accept(self, rec: int) -> None:
        """Count an accepted frame of recording ``rec`` toward its cap."""
        self._count[rec] += 1
