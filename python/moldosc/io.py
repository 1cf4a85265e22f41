"""Writing results: the one place that decides what an output path may be
and how a file gets there.

* :func:`check_output_path` / :func:`check_output_dir` refuse, before any
  work, a path that cannot become the result: empty, a directory where a
  file is wanted (or the reverse), a symbolic link or special file (a FIFO,
  a device: writing would replace it), an unsupported extension, a name too
  long for the file system, a parent that is a file or not writable.
* :func:`atomic_path` writes through a temporary file beside the target and
  renames it into place, so no half-written file is ever left; the file gets
  the permissions the user's umask gives a new file (``0666 & ~umask``), not
  the private ``0600`` of a temporary file.
* :func:`atomic_paths` does the same for several outputs of one command at
  once: either all of them appear or none.
"""

from __future__ import annotations

import contextlib
import json
import os
import stat
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

from moldosc.errors import ConfigError, OutputError

__all__ = ["FIGURE_SUFFIXES", "atomic_path", "atomic_paths", "check_output_dir", "check_output_path",
           "write_json", "write_text"]

#: Figure formats a figure output accepts (matplotlib picks the format from the suffix).
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")

#: Characters a temporary name adds to the target's (``.`` + ``-`` + mkstemp's 8).
_TEMPORARY_EXTRA = 10


def _file_mode() -> int:
    """``0666 & ~umask``: what ``open(..., "w")`` would give a new file."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _exists(path: Path) -> bool:
    try:
        os.lstat(path)
    except FileNotFoundError:
        return False
    except NotADirectoryError:
        return False
    return True


def _writable_ancestor(path: Path, key: str, text: str) -> Path:
    """The nearest existing ancestor of ``path``, checked to be a writable directory."""
    parent = path.parent
    try:
        while not _exists(parent) and parent != parent.parent:
            parent = parent.parent
    except OSError as exc:
        raise ConfigError(f"{key} = {text!r}: {exc.strerror}", key=key) from None
    if not parent.is_dir():
        raise ConfigError(f"{key} = {text!r}: {parent} is a file, not a directory", key=key)
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{key} = {text!r}: {parent} is not a writable directory", key=key)
    return parent


def check_output_path(path: str | os.PathLike, key: str, suffixes: Sequence[str] | None = None) -> Path:
    """``path`` as a file output, or a :class:`ConfigError` naming ``key`` and why not."""
    text = os.fspath(path)
    if not text:
        raise ConfigError(f"{key} = '': give a file name", key=key)
    path = Path(text)
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise ConfigError(f"{key} = {text!r}: this output's file name ends in {' or '.join(suffixes)}", key=key)
    parent = _writable_ancestor(path, key, text)
    try:
        name_max = os.pathconf(parent, "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    if len(os.fsencode(path.name)) + _TEMPORARY_EXTRA > name_max:
        raise ConfigError(f"{key}: the file name {path.name[:40]!r}… is {len(os.fsencode(path.name))} bytes; this "
                          f"file system allows {name_max - _TEMPORARY_EXTRA} (with room for the temporary name)",
                          key=key)
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return path
    except OSError as exc:
        raise ConfigError(f"{key} = {text!r}: {exc.strerror}", key=key) from None
    if stat.S_ISLNK(mode):
        raise ConfigError(f"{key} = {text!r}: is a symbolic link; the result would replace the link, not write "
                          "its target: give the target's path", key=key)
    if stat.S_ISDIR(mode):
        raise ConfigError(f"{key} = {text!r}: is a directory, not a file", key=key)
    if not stat.S_ISREG(mode):
        raise ConfigError(f"{key} = {text!r}: is a special file (device, FIFO or socket), not a regular file",
                          key=key)
    return path


def check_output_dir(path: str | os.PathLike, key: str) -> Path:
    """``path`` as a folder of outputs (made if missing), or a :class:`ConfigError`."""
    text = os.fspath(path)
    if not text:
        raise ConfigError(f"{key} = '': give a folder name", key=key)
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{key} = {text!r}: exists and is not a directory (this output is a folder of files)",
                          key=key)
    if path.is_dir():
        if not os.access(path, os.W_OK | os.X_OK):
            raise ConfigError(f"{key} = {text!r}: is not a writable directory", key=key)
        return path
    _writable_ancestor(path, key, text)
    return path


@contextlib.contextmanager
def atomic_paths(paths: Sequence[str | os.PathLike]) -> Iterator[list[Path]]:
    """Yield one temporary path beside each of ``paths``; rename them all onto
    their targets when the block succeeds, remove them all if it fails.

    The temporaries keep the targets' suffixes (writers such as matplotlib
    pick the format from it). An :class:`OSError` on the way (a full disk,
    permissions changed meanwhile) becomes an :class:`OutputError`.
    """
    targets = [Path(p) for p in paths]
    temporaries: list[Path] = []
    try:
        for target in targets:
            target.parent.mkdir(parents=True, exist_ok=True)
            fd, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.stem}-", suffix=target.suffix)
            os.close(fd)
            temporaries.append(Path(name))
        yield temporaries
        mode = _file_mode()
        for tmp in temporaries:
            os.chmod(tmp, mode)
        for tmp, target in zip(temporaries, targets):
            os.replace(tmp, target)
    except OSError as exc:
        named = {str(t): str(g) for t, g in zip(temporaries, targets)}
        where = named.get(str(exc.filename), exc.filename) if exc.filename else ", ".join(map(str, targets))
        raise OutputError(f"cannot write {where}: {exc.strerror or exc}") from None
    finally:
        for tmp in temporaries:
            if tmp.exists():
                tmp.unlink()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """:func:`atomic_paths` for one output."""
    with atomic_paths([path]) as (tmp,):
        yield tmp


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json(path: str | os.PathLike, data) -> Path:
    """Write ``data`` as indented JSON, atomically."""
    return write_text(path, json.dumps(data, indent=2, allow_nan=True) + "\n")
