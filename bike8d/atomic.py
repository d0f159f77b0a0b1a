"""Atomic file writes: a temporary file in the destination folder, renamed over the target on success.

A reader never sees a half-written file and a failed write leaves the old file (and no temporary)
behind. Every output of bike8d (datasets, checkpoints, predictions, metrics, reports) goes through here.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp") -> Iterator[str]:
    """Yield a temporary path beside `path`; on success it replaces `path`, on error it is removed.

    The folder is created if needed; the file gets mode 0644 (mkstemp's default is 0600).
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=suffix)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(data)


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        f.write(text)


def write_json_atomic(path: str | os.PathLike, obj, **dump_kwargs) -> None:
    """json.dump(obj, **dump_kwargs) into `path`, atomically."""
    with atomic_path(path, suffix=".json") as tmp, open(tmp, "w") as f:
        json.dump(obj, f, **dump_kwargs)
