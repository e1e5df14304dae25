"""One function run in a forked process beside the caller's own work.

A calibration ends in steps of a second or two each that do not need one another: the
joint solve and the halves' two solves (:mod:`rig.quality.halves`), the projection
uncertainty map and the report's figures.  On a machine of two or more cores one of each
pair runs in a child process while the caller does the other (:class:`Beside`).

The child is forked (Linux): it starts with the caller's memory as it is, so only its
result is pickled (back, through a pipe).  Its function must not use OpenCV's own thread
pool (a forked child inherits the pool's bookkeeping but not its threads;
:mod:`rig.detection.workers` forks its workers before that pool exists): numpy, scipy and
matplotlib's Agg only.  Where there is no fork, one core, or the caller is a daemon
process (which may not have children), the function runs in the caller when its result is
asked for: the same result, later.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
from functools import partial

__all__ = ["Beside"]

_FORK = multiprocessing.get_context("fork") if sys.platform.startswith("linux") else None


def _run(fn, send) -> None:
    """The child: ``fn()``'s result, or the exception it raised, sent back."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # cancel() ends it, whatever its caller's
    try:
        out = (True, fn())
    except BaseException as exc:  # noqa: BLE001 - raised again in the caller
        out = (False, exc)
    try:
        send.send(out)
    except Exception as exc:  # noqa: BLE001 - an unpicklable result: say so
        send.send((False, RuntimeError(f"the result of {fn} could not be sent back: {exc}")))
    send.close()


class Beside:
    """``fn(*args, **kwargs)`` started now in a forked child; :meth:`result` waits for it.

    Parameters
    ----------
    fn : callable
        Of numpy/scipy/matplotlib work (module doc); its result must pickle.
    args : tuple
    kwargs : dict, optional
        Its arguments (not pickled: the child has them already).
    fork : bool
        False runs it in the caller (when :meth:`result` is asked; a caller held to one
        core).

    Attributes
    ----------
    forked : bool
        Whether a child runs it (else :meth:`result` calls it).
    """

    def __init__(self, fn, args: tuple = (), kwargs: dict | None = None, fork: bool = True):
        self._fn = partial(fn, *args, **(kwargs or {}))
        self._proc = self._recv = None
        self._done = False
        if not fork or _FORK is None or (os.cpu_count() or 1) < 2 \
                or multiprocessing.current_process().daemon:
            return
        self._recv, send = _FORK.Pipe(duplex=False)
        # a daemon: it ends with the caller, should the caller stop first
        self._proc = _FORK.Process(target=_run, args=(self._fn, send), daemon=True)
        self._proc.start()
        send.close()

    @property
    def forked(self) -> bool:
        return self._proc is not None

    def result(self):
        """The function's result (its exception raised here); once."""
        if self._done:
            raise RuntimeError("Beside.result() is given once")
        self._done = True
        if self._proc is None:
            return self._fn()
        try:
            ok, value = self._recv.recv()
        except Exception:  # noqa: BLE001 - ended without a result (killed), or one that
            ok, value = None, None  # does not unpickle: the work is done here, as it would be
        finally:
            self._recv.close()
            self._proc.join()
        if ok is None:
            return self._fn()
        if not ok:
            raise value
        return value

    def cancel(self) -> None:
        """Stop the child (the caller failed: its result is not wanted)."""
        self._done = True
        if self._proc is not None and self._proc.is_alive():
            self._proc.terminate()
            self._proc.join()
        if self._recv is not None:
            self._recv.close()
