"""Row-selective reading of ``.npz`` members: the scored frames without decoding the rest.

``np.savez`` stores each array as an uncompressed ("stored") zip member holding a ``.npy`` file;
such a member is memory-mapped at its offset in the zip and only the requested rows are copied
out (the pages of the other frames are never touched, and no CRC pass runs over the whole file).
Compressed members (``np.savez_compressed``) cannot be sliced and are decoded whole, as before.
"""

from __future__ import annotations

import mmap
import re
import struct
import zipfile
from pathlib import Path

import numpy as np
from jaxtyping import Int

_LOCAL_HEADER = struct.Struct("<4s5H3L2H")  # signature … file name length, extra field length


class NpzMembers:
    """The arrays of one ``.npz`` file, opened for row-selective reads.

    Use as a context manager; ``names`` lists the members (without ``.npy``).
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._zip = zipfile.ZipFile(self.path)
        self._info = {i.filename[:-4]: i for i in self._zip.infolist() if i.filename.endswith(".npy")}
        self._file = open(self.path, "rb")
        self._map = None  # one read-only map of the whole file, made on the first stored member

    def __enter__(self) -> "NpzMembers":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._zip.close()
        self._file.close()
        self._map = None  # the map itself closes when no array taken from it is left

    @property
    def names(self) -> set[str]:
        return set(self._info)

    def _stored_array(self, name: str) -> np.ndarray | None:
        """A read-only view of a stored member in the file's memory map, or ``None`` where it
        cannot be mapped."""
        info = self._info[name]
        if info.compress_type != zipfile.ZIP_STORED:
            return None
        f = self._file
        f.seek(info.header_offset)
        head = f.read(_LOCAL_HEADER.size)
        fields = _LOCAL_HEADER.unpack(head)
        if fields[0] != b"PK\x03\x04":
            raise zipfile.BadZipFile(f"bad local header of member {info.filename}")
        start = info.header_offset + _LOCAL_HEADER.size + fields[-2] + fields[-1]
        f.seek(start)
        version = np.lib.format.read_magic(f)
        if version not in ((1, 0), (2, 0)):
            return None
        shape, fortran, dtype = _read_header(f, version)
        if dtype.hasobject:
            raise ValueError(f"member {name} holds Python objects (not allowed)")
        offset = f.tell()
        n_bytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        if offset + n_bytes > start + info.file_size:
            raise zipfile.BadZipFile(f"member {info.filename} is shorter than its header says")
        if n_bytes == 0:
            return np.zeros(shape, dtype=dtype, order="F" if fortran else "C")
        if self._map is None:
            self._map = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        return np.ndarray(shape, dtype=dtype, buffer=self._map, offset=offset, order="F" if fortran else "C")

    def array(self, name: str) -> np.ndarray:
        """Member ``name``: a read-only memory map where it is stored uncompressed, else decoded."""
        mm = self._stored_array(name)
        if mm is not None:
            return mm
        with self._zip.open(self._info[name]) as fh:
            return np.lib.format.read_array(fh, allow_pickle=False)

    def read(self, name: str, rows: Int[np.ndarray, " n"] | None = None) -> np.ndarray:
        """Member ``name`` (all of it, or only ``rows`` along the first axis) as an in-memory array."""
        a = self.array(name)
        if rows is None or a.ndim == 0:
            return np.array(a)
        return np.asarray(a[rows])


# the header np.save writes (numpy's own reader parses it with ast.literal_eval, ~0.2 ms a member)
_HEADER = re.compile(
    r"\{'descr': '([<>|=]?[a-zA-Z]\d*)', 'fortran_order': (True|False), "
    r"'shape': \(((?:\d+, ?)*\d*)\), \} *\n"
)


def _read_header(f, version: tuple[int, int]) -> tuple[tuple[int, ...], bool, np.dtype]:
    """``(shape, fortran_order, dtype)`` of the ``.npy`` header at ``f``'s position (after the magic);
    the standard form is matched directly, anything else goes to numpy's parser."""
    pos = f.tell()
    size = struct.unpack("<H" if version == (1, 0) else "<I", f.read(2 if version == (1, 0) else 4))[0]
    text = f.read(size)
    m = _HEADER.fullmatch(text.decode("latin1"))
    if m is not None:
        dtype = np.dtype(m.group(1))
        if dtype.names is None and dtype.subdtype is None:
            return (
                tuple(int(d) for d in m.group(3).replace(" ", "").split(",") if d),
                m.group(2) == "True",
                dtype,
            )
    f.seek(pos)
    reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    return reader(f)


def rows_of(
    frame_index: Int[np.ndarray, " frames"],
    frames: Int[np.ndarray, " n"] | None = None,
    stride: int | None = None,
) -> Int[np.ndarray, " rows"] | None:
    """Positions in ``frame_index`` (``[T]``) of the frames listed in ``frames`` and on ``stride``
    (``frame_index % stride == 0``), in file order; ``None`` (all rows) when neither is given or
    the index is not 1-D (reported by validation)."""
    fi = np.asarray(frame_index)
    if (frames is None and stride is None) or fi.ndim != 1:
        return None
    keep = np.ones(fi.shape, dtype=bool)
    if stride is not None:
        keep &= fi % int(stride) == 0
    if frames is not None:
        keep &= np.isin(fi, np.asarray(frames, dtype=np.int64))
    return np.flatnonzero(keep)
