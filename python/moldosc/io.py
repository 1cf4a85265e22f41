"""Reading inputs and writing results: the one place that decides what an
input or output path may be and how a file gets there.

* :func:`check_input_file` refuses, before anything opens it, an input that
  is not a readable regular file: missing, a directory, a FIFO or device
  (opening one would block or read forever), unreadable.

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
* Every file an output replaces is named on standard error
  (:func:`announce_replaced`): ``moldosc: replaced FILE``.
* :data:`STDOUT` (``-``) names standard output for an output that allows it
  (``check_output_path(..., stdout=True)``); :func:`write_csv` writes a table
  to a path (atomically) or to an open stream such as standard output.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import shutil
import stat
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from io import BytesIO
from pathlib import Path
from typing import Any, TextIO

from moldosc.errors import ConfigError, OutputError
from moldosc.stopping import checkpoint

__all__ = ["FIGURE_SUFFIXES", "STDOUT", "TEXT_INPUT_BYTES", "atomic_dir", "atomic_path", "atomic_paths",
           "check_input_file", "check_output_dir", "check_output_path", "check_replaceable", "file_mode", "is_stdout",
           "write_csv", "write_hdf5", "write_json", "write_text"]

#: Figure formats a figure output accepts (matplotlib picks the format from the suffix).
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")

#: The output name that means standard output, for an output that accepts it.
STDOUT = "-"

#: Largest configuration or spec file (a plant's is a few kB; a spec with a long frequency schedule tens).
TEXT_INPUT_BYTES = 2**20

#: Characters a temporary name adds to the target's (``.`` + ``-`` + mkstemp's 8).
_TEMPORARY_EXTRA = 10


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def file_mode() -> int:
    """``0666 & ~umask``: what ``open(..., "w")`` would give a new file."""
    return 0o666 & ~_umask()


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


def _existing_mode(path: Path, key: str, text: str, *, follow: bool) -> int | None:
    """``st_mode`` of ``path`` (of the link itself unless ``follow``), None if it does not exist."""
    try:
        return (os.stat(path) if follow else os.lstat(path)).st_mode
    except FileNotFoundError:
        return None
    except OSError as exc:
        shown = text if len(text) <= 80 else text[:60] + "…"
        raise ConfigError(f"{key} = {shown!r}: {exc.strerror}", key=key) from None


def check_input_file(path: str | os.PathLike, key: str | None = None, max_bytes: int | None = None) -> Path:
    """``path`` as an input file to read, or a :class:`ConfigError` saying why not.

    The message starts with ``key = 'path'`` (a configuration key or argument,
    carried as the error's ``key``), or with the path itself if ``key`` is
    None. A symbolic link is followed (reading through one changes nothing).
    ``max_bytes`` bounds a file that is read whole as text (a configuration,
    a spec): one far larger is not what it claims to be, and parsing it would
    take minutes before failing.
    """
    text = os.fspath(path)
    shown = f"{key} = {text!r}" if key else text
    if not text:
        raise ConfigError(f"{shown or 'the input'}: give a file name", key=key)
    try:
        status = os.stat(text)
    except FileNotFoundError:
        raise ConfigError(f"{shown}: cannot read: no such file", key=key) from None
    except OSError as exc:
        raise ConfigError(f"{shown}: cannot read: {exc.strerror or exc}", key=key) from None
    except ValueError:  # a NUL character in the name
        raise ConfigError(f"{shown}: cannot read: not a valid file name", key=key) from None
    if stat.S_ISDIR(status.st_mode):
        raise ConfigError(f"{shown}: cannot read: a directory, not a file", key=key)
    if not stat.S_ISREG(status.st_mode):
        raise ConfigError(f"{shown}: cannot read: a special file (FIFO, device or socket), not a regular file; "
                          "copy the data to a file first", key=key)
    if not os.access(text, os.R_OK):
        raise ConfigError(f"{shown}: cannot read: permission denied", key=key)
    if max_bytes is not None and status.st_size > max_bytes:
        raise ConfigError(f"{shown}: {status.st_size} bytes; this file is read whole as text and may have at most "
                          f"{max_bytes} ({max_bytes // 2**20} MiB)", key=key)
    return Path(text)


def is_stdout(path: str | os.PathLike | None) -> bool:
    """Whether ``path`` is :data:`STDOUT`, the name of standard output."""
    return path is not None and os.fspath(path) == STDOUT


def check_output_path(path: str | os.PathLike, key: str, suffixes: Sequence[str] | None = None, *,
                      stdout: bool = False) -> Path | None:
    """``path`` as a file output, or a :class:`ConfigError` naming ``key`` and why not.

    With ``stdout``, :data:`STDOUT` (``-``) is standard output, returned as
    ``None``; without, it is refused like any other name without the suffix
    (a file named ``-`` is ``./-``).
    """
    text = os.fspath(path)
    if stdout and text == STDOUT:
        return None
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
    mode = _existing_mode(path, key, text, follow=False)
    if mode is None:
        return path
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
    _writable_ancestor(path, key, text)
    # A symlinked folder is a folder: its files go where it points.
    mode = _existing_mode(path, key, text, follow=True)
    if mode is None:
        return path
    if not stat.S_ISDIR(mode):
        raise ConfigError(f"{key} = {text!r}: exists and is not a directory (this output is a folder of files)",
                          key=key)
    if not os.access(path, os.W_OK | os.X_OK):
        raise ConfigError(f"{key} = {text!r}: is not a writable directory", key=key)
    return path


def _renamed(text: str, names: dict[str, str]) -> str:
    """``text`` with temporary paths replaced by the outputs they stand for."""
    for temporary, target in names.items():
        text = text.replace(temporary, target)
    return text


#: The temporaries :func:`atomic_paths` holds now (a writer nested in another writes onto the outer one's).
_TEMPORARIES: set[str] = set()


def announce_replaced(paths: Sequence[Path]) -> None:
    """Say on standard error which existing files an output has just replaced (every output's one rule: a
    result is never replaced without a word)."""
    if len(paths) == 1:
        print(f"moldosc: replaced {paths[0]}", file=sys.stderr)
    elif paths:
        folders = sorted({str(p.parent) for p in paths})
        where = folders[0] if len(folders) == 1 else ", ".join(folders)
        print(f"moldosc: replaced {len(paths)} files in {where} ({', '.join(p.name for p in paths[:6])}"
              f"{', …' if len(paths) > 6 else ''})", file=sys.stderr)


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
            _TEMPORARIES.add(name)
        yield temporaries
        checkpoint()  # a stop that came while writing: nothing is committed
        mode = file_mode()
        for tmp in temporaries:
            os.chmod(tmp, mode)
        # A writer that writes atomically itself replaces our own temporary: that is no user's file.
        existed = [target for target in targets if target.is_file() and str(target) not in _TEMPORARIES]
        for tmp, target in zip(temporaries, targets):
            os.replace(tmp, target)
        announce_replaced(existed)
    except OutputError as exc:
        # A writer that itself writes atomically failed: its message names our temporaries.
        raise OutputError(_renamed(str(exc), {str(t): str(g) for t, g in zip(temporaries, targets)})) from None
    except OSError as exc:
        named = {str(t): str(g) for t, g in zip(temporaries, targets)}
        where = named.get(str(exc.filename), exc.filename) if exc.filename else ", ".join(map(str, targets))
        raise OutputError(f"cannot write {where}: {exc.strerror or exc}") from None
    finally:
        for tmp in temporaries:
            _TEMPORARIES.discard(str(tmp))
            if tmp.exists():
                tmp.unlink()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """:func:`atomic_paths` for one output."""
    with atomic_paths([path]) as (tmp,):
        yield tmp


def write_hdf5(path: str | os.PathLike, build: Callable[[Any], None]) -> Path:
    """Write an HDF5 file that ``build(file)`` fills, atomically.

    The file is built in memory and written to disk by Python, so a full disk
    or a vanished folder is an :class:`OutputError` like any other output's,
    never a failure inside HDF5's own close (which can take the process down).
    """
    import h5py

    buffer = BytesIO()
    with h5py.File(buffer, "w") as f:
        build(f)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buffer.getbuffer())
    return Path(path)


def _kind(mode: int) -> str:
    return ("a directory" if stat.S_ISDIR(mode) else "a symbolic link" if stat.S_ISLNK(mode)
            else "a special file (device, FIFO or socket)")


def check_replaceable(folder: str | os.PathLike, names: Iterable[str], shown: str | None = None) -> None:
    """Refuse to write ``names`` into ``folder`` where one of them may not be replaced.

    The same rule as :func:`check_output_path` for each file: an existing
    directory, symbolic link or special file of the same name is refused
    (replacing a link would not write where it points). Commands apply it to
    the names a folder output declares before their work starts, and
    :func:`atomic_dir` again to the files actually written before any moves.
    """
    target = Path(folder)
    for name in names:
        try:
            mode = os.lstat(target / name).st_mode
        except (FileNotFoundError, NotADirectoryError):
            continue
        if not stat.S_ISREG(mode):
            raise OutputError(f"cannot write {Path(shown or folder) / name}: the folder holds {_kind(mode)} of that "
                              "name, where this output writes a file: move it away and run again")


def _check_replaceable(work: Path, target: Path, shown: str) -> list[str]:
    """Names of ``work``'s files, once every one of them may replace its namesake in ``target``."""
    names = sorted(item.name for item in work.iterdir())
    check_replaceable(target, names, shown)
    return names


def _move_all_or_none(work: Path, target: Path, names: list[str]) -> None:
    """Move ``names`` from ``work`` into ``target``; if one move fails, undo the others.

    The files they replace wait in a folder of their own until every move
    has succeeded; if even putting them back fails, that folder is kept and
    named in the error, so an old result is never lost.
    """
    aside = Path(tempfile.mkdtemp(dir=target, prefix=".moldosc-replaced-"))
    existed = [target / name for name in names if os.path.lexists(target / name)]
    moved: list[str] = []
    try:
        for name in names:
            if os.path.lexists(target / name):
                os.replace(target / name, aside / name)
            os.replace(work / name, target / name)
            moved.append(name)
    except OSError as exc:
        undo = [(target / name, work / name) for name in reversed(moved)]
        undo += [(old, target / old.name) for old in list(aside.iterdir())]
        for source, destination in undo:
            with contextlib.suppress(OSError):
                os.replace(source, destination)
        if any(aside.iterdir()):
            raise OutputError(f"cannot write {exc.filename or target}: {exc.strerror or exc}; the files it was to "
                              f"replace are kept in {aside}") from None
        aside.rmdir()
        raise
    shutil.rmtree(aside, ignore_errors=True)
    announce_replaced(existed)


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary folder to fill; on success its files take their places
    in ``path`` (made if missing; same-named files are replaced, others left),
    on failure it is removed: a folder of outputs is never left half-written.

    Into an existing folder the files move all or none: every name is checked
    first (:func:`_check_replaceable`), the files they replace are set aside
    and put back if a move fails. The temporary folder lives inside an existing
    ``path`` (through a symbolic link, on the file system the files go to, so
    every move is a rename) and beside a new one.
    """
    target = Path(path)
    exists = target.is_dir()
    try:
        if not exists:
            target.parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(dir=target if exists else target.parent,
                                     prefix=".moldosc-" if exists else f".{target.name}-"))
    except OSError as exc:
        raise OutputError(f"cannot write {target}: {exc.strerror or exc}") from None
    try:
        yield work
        checkpoint()
        if not exists:
            os.chmod(work, 0o777 & ~_umask())
            os.replace(work, target)
            return
        _move_all_or_none(work, target, _check_replaceable(work, target, str(path)))
    except OutputError as exc:
        raise OutputError(_renamed(str(exc), {str(work): str(target)})) from None
    except OSError as exc:
        where = _renamed(str(exc.filename), {str(work): str(target)}) if exc.filename else str(target)
        raise OutputError(f"cannot write {where}: {exc.strerror or exc}") from None
    finally:
        shutil.rmtree(work, ignore_errors=True)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_csv(target: str | os.PathLike | TextIO, rows: Iterable[Sequence[object]]) -> None:
    """Write ``rows`` (the header row first) as CSV to ``target``: an open
    text stream (standard output) as it is, a path atomically.

    Lines end in ``\\n``; numbers are written as Python's ``repr`` writes
    them, every digit, so that they read back bit for bit; ``True``/``False``
    as ``true``/``false``.
    """
    def write(stream: TextIO) -> None:
        writer = csv.writer(stream, lineterminator="\n")
        for row in rows:
            writer.writerow(["true" if v is True else "false" if v is False else v for v in row])

    if isinstance(target, (str, os.PathLike)):
        with atomic_path(target) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
            write(f)
    else:
        write(target)


def write_json(path: str | os.PathLike, data) -> Path:
    """Write ``data`` as indented JSON, atomically."""
    return write_text(path, json.dumps(data, indent=2, allow_nan=True) + "\n")
