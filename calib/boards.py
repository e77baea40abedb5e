"""Calibration targets by spec: :func:`parse_board` and the board types it knows.

Each board type lives in its own module and registers itself under its spec prefix
(:func:`calib.board_base.register`)::

    charuco:COLSxROWS:SQUARE:MARKER:DICT[:legacy]   (squares; lengths in mm)
    checkerboard:COLSxROWS:SQUARE                  (inner corners; length in mm)
"""

from __future__ import annotations

import calib.charuco  # noqa: F401  (registers charuco:)
import calib.checkerboard  # noqa: F401  (registers checkerboard:)
from calib.board_base import BOARDS, Board
from calib.board_base import FrameResult as FrameResult
from calib.board_base import edge_sharpness as edge_sharpness
from calib.board_base import register as register
from mvbench.errors import InputError


def parse_board(spec: "str | Board") -> Board:
    """Build a :class:`Board` from a spec string (a :class:`Board` is returned unchanged).

    Raises:
        InputError: unknown prefix or malformed fields, with the expected form.
    """
    if isinstance(spec, Board):
        return spec
    fields = str(spec).strip().split(":")
    kind = fields[0].lower()
    if kind not in BOARDS:
        raise InputError(None, f"unknown board type {fields[0]!r} in {spec!r}; choose from {sorted(BOARDS)}")
    return BOARDS[kind](fields[1:], str(spec))
