"""Atomic file writes: a reader sees either the previous file or the complete new one.

The new content goes to a temporary file in the destination's directory (same file system,
so the final :func:`os.replace` is atomic), is flushed and ``fsync``-ed, and only then
replaces the destination.  On any exception the temporary file is removed and a previous
file at the destination is left untouched.

Examples
--------
>>> with atomic_write("rig.json") as f:          # doctest: +SKIP
...     f.write(text)
>>> with atomic_path("rig.yaml") as tmp:         # doctest: +SKIP
...     fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)  # writers that want a path
...     ...
...     fs.release()
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import IO


def _fsync_path(path: Path) -> None:
    """Flush a closed file's data to disk."""
    fd = os.open(path, os.O_RDWR)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_directory(directory: Path) -> None:
    """Make the rename durable (POSIX); a no-op where directories cannot be opened."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _create_temp(path: Path) -> Path:
    """Create an empty, exclusive temporary file next to ``path``, keeping its extension.

    The temporary name ends with the destination's suffix (``.rig.yaml.1a2b3c.tmp.yaml``) so
    that writers choosing the format by extension (``cv2.FileStorage``) pick the same one.
    Created with mode 0o666 minus the umask, as :func:`open` would.
    """
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp{path.suffix}")
        try:
            fd = os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return tmp
    raise FileExistsError(f"could not create a temporary file next to {path}")  # pragma: no cover


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path to write; on success it atomically replaces ``path``.

    Parameters
    ----------
    path : str or path-like
        Destination.  Its directory must exist.

    Yields
    ------
    tmp : pathlib.Path
        An empty file in the same directory with the same extension.  Write it completely
        (and close it) inside the ``with`` block.

    Raises
    ------
    FileNotFoundError
        If the destination's directory does not exist.
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise FileNotFoundError(
            f"cannot write {path}: directory {directory} does not exist; create it first"
        )
    tmp = _create_temp(path)
    try:
        yield tmp
        if path.exists():
            # Keep the permissions of the file being replaced.
            with contextlib.suppress(OSError):
                shutil.copymode(path, tmp)
        _fsync_path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_directory(directory)


@contextlib.contextmanager
def atomic_write(
    path: str | os.PathLike, mode: str = "w", encoding: str | None = "utf-8",
    newline: str | None = None,
) -> Iterator[IO]:
    """Open a temporary file for writing; on success it atomically replaces ``path``.

    Parameters
    ----------
    path : str or path-like
        Destination.  Its directory must exist.
    mode : {"w", "wb"}
        Text or binary.
    encoding, newline
        As :func:`open` (``encoding`` is ignored in binary mode).

    Yields
    ------
    f : file object
        Flushed and ``fsync``-ed before the rename.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    with atomic_path(path) as tmp:
        if "b" in mode:
            f = open(tmp, mode)  # noqa: SIM115 - closed below
        else:
            f = open(tmp, mode, encoding=encoding, newline=newline)  # noqa: SIM115
        with f:
            yield f
            f.flush()
            os.fsync(f.fileno())


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write`)."""
    with atomic_write(path, "w", encoding=encoding) as f:
        f.write(text)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write`)."""
    with atomic_write(path, "wb") as f:
        f.write(data)


def write_image(path: str | os.PathLike, image) -> None:
    """Encode ``image`` by the extension of ``path`` (OpenCV) and write it atomically.

    Raises
    ------
    OSError
        When OpenCV cannot encode to that format (the path is named).
    """
    import cv2

    path = Path(path)
    ok, buf = cv2.imencode(path.suffix or ".png", image)
    if not ok:
        raise OSError(f"{path}: OpenCV cannot encode an image of shape "
                      f"{getattr(image, 'shape', '?')} as {path.suffix!r}")
    atomic_write_bytes(path, buf.tobytes())


__all__ = ["atomic_path", "atomic_write", "atomic_write_bytes", "atomic_write_text",
           "write_image"]
