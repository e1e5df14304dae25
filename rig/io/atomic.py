"""Atomic file writes: a reader sees either the previous file or the complete new one.

Also the outputs of a run as a whole: :func:`check_output_file` / :func:`check_output_dir`
before any work (a run must not fail after its computation for a reason known at its start),
then an :class:`OutputSet` that writes every file to a temporary first and renames them all
at the end (a failed or killed run replaces nothing).

The new content goes to a temporary file in the destination's directory (same file system,
so the final :func:`os.replace` is atomic), is flushed and ``fsync``-ed, and only then
replaces the destination.  On any exception the temporary file is removed and a previous
file at the destination is left untouched.  A run killed outright (SIGKILL, a power cut)
cannot remove its temporaries: their names hold the writer's process id, and the next run
that writes into the directory removes those whose process is gone
(:func:`sweep_stale_temporaries`).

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
import re
import secrets
import shutil
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from rig.errors import OutputDirectoryMissingError, OutputPathError, Terminated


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

    The temporary name ends with the destination's suffix (``.rig.yaml.4242-1a2b3c4d.tmp.yaml``)
    so that writers choosing the format by extension (``cv2.FileStorage``) pick the same one;
    it holds the writing process's id, so that a later run can tell a temporary left by a
    killed run from one being written (:func:`sweep_stale_temporaries`, run once per
    directory and process before the first temporary there).  Created with mode 0o666 minus
    the umask, as :func:`open` would.
    """
    directory = path.parent.resolve() if path.parent.exists() else path.parent
    if str(directory) not in _SWEPT:
        _SWEPT.add(str(directory))
        sweep_stale_temporaries(directory)
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp{path.suffix}")
        try:
            fd = os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return tmp
    raise FileExistsError(f"could not create a temporary file next to {path}")  # pragma: no cover


#: The name of this tool's temporaries: ``.<destination>.<pid>-<8 hex digits>.tmp<suffix>``.
TEMP_NAME = re.compile(r"^\.(?P<dest>.+)\.(?P<pid>[0-9]{1,10})-[0-9a-f]{8}\.tmp(\.[^.]*)?$")
#: Directories swept by this process (each once: later temporaries there are its own).
_SWEPT: set[str] = set()


def _process_start(pid: int) -> float | None:
    """When process ``pid`` started (s since the epoch), None if there is none; ``-inf``
    where a living process's start cannot be read (it then counts as older than any file)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except (PermissionError, OverflowError, OSError):
        pass  # alive, another user's (or a pid no kill() takes: treated as alive)
    try:
        # /proc/<pid>/stat field 22: start in clock ticks after boot (the name, field 2,
        # may hold spaces: split after its closing parenthesis)
        fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
        ticks = int(fields[19])
        boot = next(float(line.split()[1]) for line in Path("/proc/stat").read_text()
                    .splitlines() if line.startswith("btime "))
        return boot + ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration):
        return float("-inf")


def sweep_stale_temporaries(directory: str | os.PathLike) -> list[Path]:
    """Remove the temporaries (:data:`TEMP_NAME`) that runs killed mid-write left in
    ``directory``: those whose process has ended, or whose process id now belongs to a
    process started after the file was last written (the id was reused).

    A temporary of a running writer (this process's own included) is kept, and nothing that
    does not match this tool's naming is touched.

    Returns
    -------
    list of Path
        The files removed.
    """
    removed = []
    try:
        entries = list(os.scandir(directory))
    except OSError:
        return removed
    for entry in entries:
        m = TEMP_NAME.match(entry.name)
        if m is None or not entry.is_file(follow_symlinks=False):
            continue
        pid = int(m.group("pid"))
        if pid == os.getpid():
            continue
        try:
            written = entry.stat(follow_symlinks=False).st_mtime
            started = _process_start(pid)
            if started is None or started > written + 1.0:  # 1 s: the clocks' resolution
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:
            continue  # removed meanwhile, or not ours to remove
    return removed


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """Turn SIGTERM into :class:`rig.errors.Terminated` inside the ``with`` block.

    The default action of SIGTERM ends the process at once, leaving temporary files behind;
    raised as an exception, it unwinds through the ``except BaseException`` clean-ups (of
    :class:`OutputSet`, :func:`atomic_path`, ...).  The previous handler is restored on exit.
    A no-op outside the main thread, where Python cannot install signal handlers.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _raise(signum, frame):
        raise Terminated(f"terminated by signal {signum} (SIGTERM)")

    previous = signal.signal(signal.SIGTERM, _raise)
    try:
        yield
    finally:
        # None: a handler installed outside Python; the default is the closest we can restore.
        signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold SIGTERM and SIGINT until the block is done (delivered right after it)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held = {signal.SIGTERM, signal.SIGINT}
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _output_directory(path: Path) -> Path:
    return path.parent if str(path.parent) else Path(".")


class OutputSet:
    """Files written as one set: every temporary file first, then every rename.

    A run that fails (exception, Ctrl-C, SIGTERM) before :meth:`commit` replaces nothing
    and leaves no temporary file; a run that gets there replaces all the destinations in a
    burst of renames with SIGTERM and SIGINT held, so that a kill between two writes cannot
    leave files of two runs side by side.

    Examples
    --------
    >>> with OutputSet() as outputs:                      # doctest: +SKIP
    ...     save_rig(rig, outputs.path("rig.yaml"))
    ...     atomic_write_text(outputs.path("rig.json"), text)
    ... # here both are replaced, or (on an exception) neither

    Inside the ``with`` block SIGTERM raises :class:`rig.errors.Terminated`
    (:func:`sigterm_raises`).
    """

    def __init__(self):
        self._pending: list[tuple[Path, Path]] = []  # (temporary, destination)
        self._stack: contextlib.ExitStack | None = None

    def path(self, destination: str | os.PathLike, make_parents: bool = False) -> Path:
        """A new empty temporary file that :meth:`commit` renames to ``destination``.

        Parameters
        ----------
        destination : str or path-like
            The final path.  Its directory must exist unless ``make_parents``.
        make_parents : bool
            Create the missing directories of ``destination``.

        Returns
        -------
        tmp : pathlib.Path
            In the destination's directory, with its extension (writers that choose the
            format by extension pick the same one).

        Raises
        ------
        OutputDirectoryMissingError
            The directory does not exist (and ``make_parents`` is false).
        OutputPathError
            ``destination`` is already in the set, or is a directory.
        """
        destination = Path(destination)
        directory = _output_directory(destination)
        if make_parents and not directory.is_dir():
            try:
                directory.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise OutputPathError(f"cannot write {destination}: cannot create directory "
                                      f"{directory} ({exc.strerror}); choose another path"
                                      ) from None
        if not directory.is_dir():
            raise OutputDirectoryMissingError(
                f"cannot write {destination}: directory {directory} does not exist; create it "
                "first")
        if destination.is_dir():
            raise OutputPathError(f"cannot write {destination}: it is a directory; give a file "
                                  "name")
        if any(os.path.samefile(d.parent, directory) and d.name == destination.name
               for _, d in self._pending):
            raise OutputPathError(f"{destination} is written twice in one run; give each output "
                                  "its own path")
        tmp = _create_temp(destination)
        self._pending.append((tmp, destination))
        return tmp

    @property
    def destinations(self) -> list[Path]:
        """The destinations, in the order of :meth:`path`."""
        return [d for _, d in self._pending]

    def commit(self) -> list[Path]:
        """Flush every temporary file to disk, then rename each onto its destination.

        Returns
        -------
        destinations : list of pathlib.Path
        """
        for tmp, destination in self._pending:
            if destination.exists():
                # Keep the permissions of the file being replaced.
                with contextlib.suppress(OSError):
                    shutil.copymode(destination, tmp)
            _fsync_path(tmp)
        done = self.destinations
        with _signals_deferred():
            for tmp, destination in self._pending:
                os.replace(tmp, destination)
            self._pending = []
        for directory in {_output_directory(d).resolve() for d in done}:
            _fsync_directory(directory)
        return done

    def discard(self) -> None:
        """Remove every temporary file; no destination is touched.  Idempotent."""
        for tmp, _ in self._pending:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        self._pending = []

    def __enter__(self) -> OutputSet:
        self._stack = contextlib.ExitStack()
        self._stack.enter_context(sigterm_raises())
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                try:
                    self.commit()
                except BaseException:
                    self.discard()
                    raise
            else:
                self.discard()
        finally:
            self._stack.close()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path to write; on success it atomically replaces ``path``.

    An :class:`OutputSet` of one file.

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
    OutputDirectoryMissingError
        If the destination's directory does not exist (a ``FileNotFoundError``).
    """
    with OutputSet() as outputs:
        yield outputs.path(path)


def _nearest_existing(path: Path) -> Path:
    """``path`` or its closest ancestor that exists."""
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _check_creatable(path: Path, what: str) -> None:
    """Raise unless the missing directories above ``path`` can be created and written."""
    anchor = _nearest_existing(_output_directory(path))
    if not anchor.is_dir():
        raise OutputPathError(f"{what} {path}: {anchor} is a file, not a directory; choose "
                              "another path")
    if not os.access(anchor, os.W_OK | os.X_OK):
        raise OutputPathError(f"{what} {path}: no permission to write in {anchor}; choose "
                              "another path")


def check_output_file(path: str | os.PathLike, what: str = "output",
                      suffixes: tuple[str, ...] | None = None) -> Path:
    """Check, before any work, that a run can write the file ``path``.

    Parameters
    ----------
    path : str or path-like
    what : str
        How the user gave it (``"--out"``), for the message.
    suffixes : tuple of str, optional
        Accepted extensions (lower case, with the dot), e.g. ``(".yaml", ".json")``.

    Returns
    -------
    path : pathlib.Path

    Raises
    ------
    OutputPathError
        A wrong extension, an existing directory at ``path``, a file where a directory of its
        path should be, or a directory without write permission; the message names the path
        and says what to do.  Nothing is created.
    """
    path = Path(path)
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise OutputPathError(f"{what} {path}: unknown extension {path.suffix or '(none)'!r}; "
                              f"use {' or '.join(suffixes)}")
    if path.is_dir():
        raise OutputPathError(f"{what} {path} is a directory; give a file name")
    _check_creatable(path, what)
    return path


def check_output_dir(path: str | os.PathLike, what: str = "output directory") -> Path:
    """Check, before any work, that a run can write into the directory ``path``.

    Raises
    ------
    OutputPathError
        ``path`` is an existing file, a file stands where one of its parents should be, or
        there is no permission to create or write it.  Nothing is created.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputPathError(f"{what} {path} is an existing file, not a directory; give a "
                              "directory")
    _check_creatable(path / "x", what)
    return path


def check_distinct_outputs(paths: list[Path], hint: str = "") -> list[Path]:
    """``paths`` unchanged, after checking that no file is named twice (``hint`` says by
    which options, e.g. ``"by --out, or by --out and --camera-info"``).

    Raises
    ------
    OutputPathError
        The first path named twice.
    """
    seen = set()
    for p in paths:
        if p.absolute() in seen:
            by = f" ({hint})" if hint else ""
            raise OutputPathError(f"{p} would be written twice in one run{by}; give each "
                                  "output its own path")
        seen.add(p.absolute())
    return paths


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
    OutputPathError
        When OpenCV cannot encode to that format (the path is named).
    """
    import cv2

    path = Path(path)
    ok, buf = cv2.imencode(path.suffix or ".png", image)
    if not ok:
        raise OutputPathError(f"{path}: OpenCV cannot encode an image of shape "
                      f"{getattr(image, 'shape', '?')} as {path.suffix!r}")
    atomic_write_bytes(path, buf.tobytes())


__all__ = ["TEMP_NAME", "OutputSet", "atomic_path", "atomic_write", "atomic_write_bytes",
           "atomic_write_text", "check_output_dir", "check_output_file", "sigterm_raises",
           "sweep_stale_temporaries", "write_image"]
