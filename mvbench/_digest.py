"""The project's one owner of hashing: :func:`key` for payload and cache keys, :func:`file_digest`
for input files' fingerprints, hashed once and then trusted by ``stat``.

:func:`key` is the plain SHA-256 of its parts' bytes, so a single text's key is the digest any tool
(``sha256sum``) prints for it, and a value once stored or written (a table set's manifest, a subject
split, a rendered frame's seed via :func:`seed`) stays the same number.

For :func:`file_digest`, size and mtime alone are not enough: a tool that rewrites a file in place within the same second
(or restores its mtime, as ``rsync -t`` and ``cp -p`` do) leaves both unchanged while the content
differs, and a cache keyed on them serves a stale result. So the digest is a 128-bit XXH3 hash of
the bytes (the whole file up to :data:`FULL_HASH_BYTES`, else its first and last
:data:`EDGE_BYTES`; XXH3 runs at ~25 GB/s here against ~1 GB/s for BLAKE2b, and a change detector
needs no cryptographic hash; BLAKE2b where ``xxhash`` is not installed, named in the digest).

Hashing every input on every run would cost more than reading the scored frames, so a hash is
reused while the file's *stat stamp* is unchanged: size, mtime_ns, ctime_ns and inode (not the device
number, which differs between the machines that mount one network filesystem).
ctime cannot be set from user space — any write, ``utime`` or rename sets it to the present — so a
rewrite with the size and mtime restored still changes the stamp. The one gap is the timestamp
granularity (a coarse kernel clock tick, up to seconds on some network filesystems): a file changed
again within the same tick as the hash was taken keeps its stamp. As git does for its index
("racily clean" entries), a hash taken less than :data:`RACY_NS` after the file's last change is not
trusted by stamp and is taken again next time.

The hashes live in a per-process memo and, inside :func:`digest_store` (the evaluation uses its
cache folder), in small JSON files ``STORE/<dir hash>.json``, one per input folder, so a new process
stats the files instead of reading them. An unreadable store entry is simply rehashed.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import mmap
import os
import threading
import time
from pathlib import Path
from typing import Iterator

import numpy as np

FULL_HASH_BYTES = 256 * 2**20
EDGE_BYTES = 8 * 2**20
RACY_NS = 3 * 10**9  # a hash taken this soon after the file's last change is not trusted by stamp
_MEMO: dict = {}  # (path, stamp) -> (digest, trusted)
_LOCAL = threading.local()  # the active store, per thread (recordings may be evaluated in threads)


def key(*parts: str | bytes | np.ndarray, algorithm: str = "sha256") -> str:
    """Hex digest of ``parts`` fed in order with nothing between them: a ``str`` as UTF-8, ``bytes``
    as they are, an array as its C-order bytes (dtype and shape are not part of the key: a caller
    that varies them says so in a text part).

    Parts are not delimited (``key("ab") == key("a", "b")``): a caller whose parts could shift across
    a boundary joins them with a separator (``"|".join(...)``) or puts fixed-length parts (another
    key) between them.

    Args:
        parts: what the key depends on.
        algorithm: a :mod:`hashlib` name; SHA-256 unless a value already stored elsewhere must keep
            its value (the person boxes' fingerprints kept in prediction files).

    Returns:
        The lowercase hex digest (64 characters for SHA-256).

    Example:
        >>> key("a|b") == hashlib.sha256(b"a|b").hexdigest()
        True
    """
    h = hashlib.new(algorithm)
    for part in parts:
        if isinstance(part, str):
            h.update(part.encode("utf-8"))
        elif isinstance(part, (bytes, bytearray, memoryview)):
            h.update(part)
        else:
            h.update(np.ascontiguousarray(part).tobytes())
    return h.hexdigest()


def seed(*parts: str | bytes | np.ndarray) -> int:
    """A 64-bit random seed from ``parts``: the first 8 bytes of their :func:`key`, little-endian."""
    return int.from_bytes(bytes.fromhex(key(*parts)[:16]), "little")


def _active() -> dict:
    state = getattr(_LOCAL, "store", None)
    if state is None:
        state = _LOCAL.store = {"root": None, "dirs": {}, "dirty": set()}
    return state


def _stamp(st: os.stat_result) -> tuple[int, int, int, int]:
    return (st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino)


def _hasher() -> tuple[str, "hashlib._Hash"]:
    try:
        import xxhash
    except ImportError:  # a declared dependency; an environment without it only hashes slower
        return "b2b", hashlib.blake2b(digest_size=16)
    return "xxh3", xxhash.xxh3_128()


def _hash(path: Path, size: int) -> str:
    name, h = _hasher()
    with open(path, "rb") as fh:
        if size == 0:
            pass
        elif size <= FULL_HASH_BYTES:
            with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:  # no copy of the bytes
                h.update(mm)
        else:
            h.update(fh.read(EDGE_BYTES))
            fh.seek(size - EDGE_BYTES)
            h.update(fh.read(EDGE_BYTES))
    return f"{name}:{h.hexdigest()}"


def _store_dir(directory: Path) -> dict | None:
    """The stored ``{file name: [*stamp, digest]}`` of ``directory`` (``None`` outside a store)."""
    state = _active()
    root = state["root"]
    if root is None:
        return None
    folder = str(directory)
    entries = state["dirs"].get(folder)
    if entries is None:
        entries = {}
        try:
            data = json.loads(_store_file(root, folder).read_text(encoding="utf-8"))
            if data.get("dir") == folder:
                entries = {str(k): list(v) for k, v in data["files"].items()}
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            pass  # no or unreadable store: every file is hashed
        state["dirs"][folder] = entries
    return entries


def _store_file(root: Path, directory: str) -> Path:
    return root / f"{key(directory)[:20]}.json"


def file_digest(path: str | os.PathLike) -> str:
    """``"size:xxh3:hash"`` of a file's bytes, or ``"missing"``; hashed only when its stat stamp
    changed since a trusted hash (see the module docstring)."""
    path = Path(path)
    try:
        st = path.stat()
    except (FileNotFoundError, NotADirectoryError):
        return "missing"
    stamp = _stamp(st)
    memo_key = (str(path), stamp)
    hit = _MEMO.get(memo_key)
    if hit is not None and hit[1]:
        return hit[0]
    stored = _store_dir(path.parent)
    entry = stored.get(path.name) if stored is not None else None
    if entry is not None and len(entry) == 5 and tuple(entry[:4]) == stamp:
        digest = str(entry[4])
        trusted = True
    else:
        hashed_at = time.time_ns()
        digest = f"{st.st_size}:{_hash(path, st.st_size)}"
        trusted = hashed_at - max(st.st_mtime_ns, st.st_ctime_ns) >= RACY_NS
        if stored is not None:
            if trusted:
                stored[path.name] = [*stamp, digest]
            else:
                stored.pop(path.name, None)
            _active()["dirty"].add(str(path.parent))
    if len(_MEMO) > 100_000:
        _MEMO.clear()
    _MEMO[memo_key] = (digest, trusted)
    return digest


def path_digest(path: str | os.PathLike) -> str:
    """:func:`file_digest` of a file, or of a folder's files (their relative names and digests,
    recursively, in name order): the fingerprint of an asset that may be either."""
    p = Path(path)
    if not p.is_dir():
        return file_digest(p)
    return ";".join(
        f"{f.relative_to(p).as_posix()}={file_digest(f)}" for f in sorted(p.rglob("*")) if f.is_file()
    )


@contextlib.contextmanager
def digest_store(root: str | os.PathLike | None) -> Iterator[None]:
    """Keep the trusted hashes taken inside the block in ``root`` (a cache folder; ``None``: only
    the per-process memo), read from there on the next run. Written atomically on exit."""
    from mvbench import _atomic

    previous = _active()
    state = _LOCAL.store = {"root": None if root is None else Path(root), "dirs": {}, "dirty": set()}
    try:
        yield
    finally:
        _LOCAL.store = previous
        root_now, dirs, dirty = state["root"], state["dirs"], state["dirty"]
        if root_now is not None:
            for folder in sorted(dirty):
                try:
                    _atomic.write_text(
                        _store_file(root_now, folder),
                        json.dumps({"dir": folder, "files": dirs.get(folder, {})}, sort_keys=True),
                    )
                except OSError:
                    pass  # a store that cannot be written only means hashing again next run
