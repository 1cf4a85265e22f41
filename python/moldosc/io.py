"""Writing result files atomically, so no half-written file is ever left."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = ["atomic_path", "check_output_path", "write_json", "write_text"]


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    The temporary file keeps the suffix of ``path`` (writers such as
    matplotlib pick the format from it) and is removed if the writer fails.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=path.suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def check_output_path(path: str | os.PathLike, key: str) -> Path:
    """Refuse, before any work, an output path that cannot be a file:
    empty, an existing directory, or under a parent that is not a
    writable directory."""
    from moldosc.errors import ConfigError

    text = os.fspath(path)
    if not text:
        raise ConfigError(f"{key} = '': give a file name", key=key)
    path = Path(text)
    if path.is_dir():
        raise ConfigError(f"{key} = {text!r}: is a directory, not a file", key=key)
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{key} = {text!r}: {parent} is not a writable directory", key=key)
    return path


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json(path: str | os.PathLike, data) -> Path:
    """Write ``data`` as indented JSON, atomically."""
    return write_text(path, json.dumps(data, indent=2, allow_nan=True) + "\n")
