"""Content digests of input files for the result caches.

Size and mtime alone are not enough: a tool that rewrites a file in place within the same second
(or restores its mtime, as ``rsync -t`` and ``cp -p`` do) leaves both unchanged while the content
differs, and a cache keyed on them serves a stale result. The digest adds a BLAKE2b hash of the
bytes (the whole file up to :data:`FULL_HASH_BYTES`, else its first and last :data:`EDGE_BYTES`),
memoised per process for an unchanged ``stat`` so a run hashes each file once.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

FULL_HASH_BYTES = 256 * 2**20
EDGE_BYTES = 8 * 2**20
_CHUNK = 2**20
_MEMO: dict = {}


def file_digest(path: str | os.PathLike) -> str:
    """``"size:mtime_ns:blake2b"`` of a file, or ``"missing"``."""
    path = Path(path)
    try:
        st = path.stat()
    except (FileNotFoundError, NotADirectoryError):
        return "missing"
    memo_key = (str(path), st.st_size, st.st_mtime_ns, st.st_ino, st.st_ctime_ns)
    hit = _MEMO.get(memo_key)
    if hit is not None:
        return hit
    h = hashlib.blake2b(digest_size=16)
    with open(path, "rb") as fh:
        if st.st_size <= FULL_HASH_BYTES:
            for block in iter(lambda: fh.read(_CHUNK), b""):
                h.update(block)
        else:
            h.update(fh.read(EDGE_BYTES))
            fh.seek(st.st_size - EDGE_BYTES)
            h.update(fh.read(EDGE_BYTES))
    digest = f"{st.st_size}:{st.st_mtime_ns}:{h.hexdigest()}"
    if len(_MEMO) > 100_000:
        _MEMO.clear()
    _MEMO[memo_key] = digest
    return digest
