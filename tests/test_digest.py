"""Content digests of cached inputs: hashed once, trusted by stat stamp, a change always seen."""

from __future__ import annotations

import json
import os
import shutil

import pytest

from mvbench import _digest
from mvbench._digest import digest_store, file_digest


@pytest.fixture
def hashes(monkeypatch):
    """Counts the files actually read and hashed (the real hash still runs)."""
    calls = []
    real = _digest._hash

    def counting(path, size):
        calls.append(path)
        return real(path, size)

    monkeypatch.setattr(_digest, "_hash", counting)
    monkeypatch.setattr(_digest, "_MEMO", {})
    return calls


def _new_process(monkeypatch):
    monkeypatch.setattr(_digest, "_MEMO", {})  # what a fresh process starts with


def test_rewrite_with_size_and_mtime_restored_is_seen(tmp_path, monkeypatch, hashes):
    monkeypatch.setattr(_digest, "RACY_NS", 0)  # trust at once: only the stamp can reveal the change
    p = tmp_path / "f.bin"
    p.write_bytes(b"a" * 100)
    store = tmp_path / "store"
    with digest_store(store):
        d1 = file_digest(p)
    st = p.stat()
    with open(p, "r+b") as fh:  # in place: same inode, same size
        fh.write(b"b" * 100)
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert (p.stat().st_size, p.stat().st_mtime_ns, p.stat().st_ino) == (
        st.st_size,
        st.st_mtime_ns,
        st.st_ino,
    )
    with digest_store(store):
        d2 = file_digest(p)  # same process: the memo must not serve the old hash
    _new_process(monkeypatch)
    with digest_store(store):
        d3 = file_digest(p)  # new process: nor the store
    assert d1 != d2 == d3
    assert d1.split(":")[0] == d2.split(":")[0] == "100"
    assert len(hashes) == 2  # the new content was hashed once, then served by its new stamp


def test_unchanged_file_is_not_read_again(tmp_path, monkeypatch, hashes):
    monkeypatch.setattr(_digest, "RACY_NS", 0)
    p = tmp_path / "f.bin"
    p.write_bytes(os.urandom(5000))
    store = tmp_path / "store"
    with digest_store(store):
        d1 = file_digest(p)
    assert len(hashes) == 1 and len(list(store.glob("*.json"))) == 1
    _new_process(monkeypatch)
    with digest_store(store):
        assert file_digest(p) == d1
    assert len(hashes) == 1  # stat only
    q = tmp_path / "copy" / "f.bin"  # a copy (new inode, new folder): hashed, same content digest
    q.parent.mkdir()
    shutil.copy2(p, q)
    with digest_store(store):
        assert file_digest(q) == d1
    assert len(hashes) == 2


def test_racy_hash_is_taken_again(tmp_path, monkeypatch, hashes):
    """A file changed just before it was hashed could change again within the same timestamp tick:
    its hash is not stored, so the next run hashes it again."""
    monkeypatch.setattr(_digest, "RACY_NS", 10**18)
    p = tmp_path / "f.bin"
    p.write_bytes(b"x" * 10)
    store = tmp_path / "store"
    for _ in range(2):
        _new_process(monkeypatch)
        with digest_store(store):
            file_digest(p)
            file_digest(p)  # the memo does not trust it either
    assert len(hashes) == 4
    stored = [json.loads(f.read_text()) for f in store.glob("*.json")]
    assert all(not s["files"] for s in stored)


def test_missing_and_corrupt_store(tmp_path, monkeypatch, hashes):
    monkeypatch.setattr(_digest, "RACY_NS", 0)
    assert file_digest(tmp_path / "missing") == "missing"
    p = tmp_path / "f.bin"
    p.write_bytes(b"abc")
    store = tmp_path / "store"
    with digest_store(store):
        d = file_digest(p)
    for f in store.glob("*.json"):
        f.write_text("{not json")
    _new_process(monkeypatch)
    with digest_store(store):
        assert file_digest(p) == d  # rehashed, not an error
    assert len(hashes) == 2


def test_without_xxhash_blake2b_is_used(tmp_path, monkeypatch):
    import sys

    p = tmp_path / "f.bin"
    p.write_bytes(b"abc" * 1000)
    fast = _digest._hash(p, p.stat().st_size)
    monkeypatch.setitem(sys.modules, "xxhash", None)  # import fails
    slow = _digest._hash(p, p.stat().st_size)
    assert fast.startswith("xxh3:") and slow.startswith("b2b:") and fast != slow
    import hashlib

    assert slow == "b2b:" + hashlib.blake2b(b"abc" * 1000, digest_size=16).hexdigest()


def test_key_is_the_plain_sha256_of_its_parts_bytes():
    """A text's key is what ``sha256sum`` prints (the manifest's file digests rely on it); parts
    are fed in order, arrays as their C-order bytes."""
    import hashlib

    import numpy as np

    from mvbench._digest import key, seed

    assert key("a|b") == hashlib.sha256(b"a|b").hexdigest() == key("a|", b"b")
    a = np.arange(6, dtype=np.float32).reshape(2, 3).T  # not C-contiguous
    assert key(a, "x") == hashlib.sha256(a.tobytes() + b"x").hexdigest()
    assert key("host", algorithm="sha1") == hashlib.sha1(b"host").hexdigest()
    assert seed("rec|cam01") == int.from_bytes(hashlib.sha256(b"rec|cam01").digest()[:8], "little")
