"""sha256 of a file: the one digest that names weights files in manifests, init records and the
service's model versions (no torch, so the web layer may use it)."""

from __future__ import annotations

import hashlib
from pathlib import Path

__all__ = ["file_sha256"]

#: Bytes read at a time, so a large weights file is never held in memory whole.
_BLOCK = 1 << 20


def file_sha256(path: str | Path) -> str:
    """The sha256 (64 hex digits) of the bytes of the file at ``path``."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as handle:
        for block in iter(lambda: handle.read(_BLOCK), b""):
            digest.update(block)
    return digest.hexdigest()
