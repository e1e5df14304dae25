"""The rerun executable and viewer processes: lookup, ``rrd verify``, analytics, local viewer.

Everything here runs the ``rerun`` binary that ships in the rerun-sdk wheel (``rerun_cli``,
0.41.0 pinned in pyproject); nothing is written to a recording.  :class:`rig.viz.recording.
Recording` uses :func:`spawn_local_viewer` for ``spawn=True``; tests use :func:`verify_rrd`
and :func:`disable_analytics`.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path


def rerun_executable() -> str | None:
    """Path of the ``rerun`` binary shipped in the rerun-sdk wheel (``rerun_cli``), or None."""
    try:
        import rerun_cli
    except ImportError:
        rerun_cli = None
    if rerun_cli is not None:
        exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform == "win32" else
                                                 "rerun")
        if exe.is_file() and os.access(exe, os.X_OK):
            return str(exe)
    import shutil

    return shutil.which("rerun")


def verify_rrd(path, timeout: float = 60.0) -> str:
    """Run ``rerun rrd verify --check-footers true PATH``; return its output, raise on failure.

    Raises
    ------
    FileNotFoundError
        No ``rerun`` executable is available.
    RuntimeError
        The file does not verify (truncated, no footer, undecodable chunks).
    """
    exe = rerun_executable()
    if exe is None:
        raise FileNotFoundError("the rerun CLI is not installed (rerun_cli of rerun-sdk)")
    res = subprocess.run([exe, "rrd", "verify", "--check-footers", "true", str(path)],
                         capture_output=True, text=True, timeout=timeout)
    out = (res.stdout + res.stderr).strip()
    if res.returncode != 0:
        raise RuntimeError(f"rerun rrd verify {path} failed ({res.returncode}): {out}")
    return out


def disable_analytics(env: dict[str, str] | None = None) -> None:
    """Opt out of rerun's usage analytics: ``rerun analytics disable`` (the documented switch).

    It writes ``analytics_enabled: false`` to ``$XDG_CONFIG_HOME/rerun/analytics.json``
    (``~/.config/rerun`` by default) for the user in ``env`` (default: this process's
    environment).  Only the viewer sends analytics; writing ``.rrd`` files sends nothing.
    rerun 0.41 has no environment variable that turns analytics off (``FORCE_RERUN_ANALYTICS``
    forces them on; an existing ``CI`` variable turns them off, undocumented).
    """
    exe = rerun_executable()
    if exe is None:
        raise FileNotFoundError("the rerun CLI is not installed (rerun_cli of rerun-sdk)")
    subprocess.run([exe, "analytics", "disable"], env=env, check=True, capture_output=True,
                   timeout=60)


def _port_open(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def spawn_local_viewer(port: int = 9876, timeout: float = 20.0,
                       extra_args: tuple[str, ...] = ()) -> subprocess.Popen | None:
    """Start a native viewer whose gRPC server binds 127.0.0.1 only; wait until it listens.

    ``rr.spawn()`` would start ``rerun --port PORT`` whose server binds ``0.0.0.0`` (the
    CLI's default); this passes ``--bind 127.0.0.1``.  If something already listens on
    ``127.0.0.1:port``, nothing is started and None is returned.
    """
    if _port_open(port):
        return None
    exe = rerun_executable()
    if exe is None:
        raise FileNotFoundError("the rerun CLI is not installed (rerun_cli of rerun-sdk)")
    import tempfile

    env = dict(os.environ, RERUN_APP_ONLY="true")
    # The viewer's stderr goes to a file: an unread pipe would block it once full.
    errlog = tempfile.TemporaryFile()
    proc = subprocess.Popen(
        [exe, "--bind", "127.0.0.1", "--port", str(port), "--expect-data-soon", *extra_args],
        env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=errlog,
        start_new_session=True,  # Ctrl-C in the terminal does not kill the viewer
    )
    proc.errlog = errlog  # type: ignore[attr-defined]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            errlog.seek(0)
            err = errlog.read().decode(errors="replace")
            raise RuntimeError(f"the rerun viewer exited with {proc.returncode}: {err[-2000:]}")
        if _port_open(port):
            return proc
        time.sleep(0.1)
    proc.terminate()
    raise TimeoutError(f"the rerun viewer did not listen on 127.0.0.1:{port} in {timeout} s")

__all__ = ["disable_analytics", "rerun_executable", "spawn_local_viewer", "verify_rrd"]
