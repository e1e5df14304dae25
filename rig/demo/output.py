"""The demo's output folder: only what the demo wrote is ever removed.

Every file a run writes below ``DIR`` is listed in ``DIR/demo_manifest.json``, rewritten
atomically after every stage and when the run ends, however it ends; ``--force`` removes
those files only, so the user's own files in that folder stay.
"""

from __future__ import annotations

import json
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from rig.io.atomic import atomic_write_text

#: The demo's record of the files it wrote under ``DIR`` (POSIX paths relative to ``DIR``),
#: rewritten atomically after every stage and when the run ends, however it ends.
MANIFEST = "demo_manifest.json"


def files_under(out: Path) -> set[str]:
    """Every file below ``out`` (recursively), as POSIX paths relative to ``out``."""
    return {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}


def write_manifest(out: Path, before: set[str]) -> None:
    """Record the files of this run: those below ``out`` now that were not there at its start
    (``before``, the user's own files once the previous run's are gone)."""
    names = sorted(files_under(out) - before - {MANIFEST})
    atomic_write_text(out / MANIFEST, json.dumps({"written_by": "rig demo", "files": names},
                                                 indent=1))


def manifest_files(out: Path) -> list[str]:
    """The files the previous run recorded in ``out/demo_manifest.json``, each checked to lie
    inside ``out``; raises ``FileExistsError`` (nothing removed) when it cannot be trusted."""
    path = out / MANIFEST
    hint = "so --force removes nothing; empty the folder yourself or choose another --out"
    if not path.is_file():
        raise FileExistsError(f"{out} is not empty and holds no {MANIFEST} (it was not written "
                              f"by this version of rig demo), {hint}")
    try:
        names = json.loads(path.read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise FileExistsError(f"{path}: unreadable demo manifest ({exc}), {hint}") from None
    root = out.resolve()
    for name in names if isinstance(names, list) else [names]:
        p = PurePosixPath(name) if isinstance(name, str) else None
        if (p is None or p.is_absolute() or ".." in p.parts or not p.parts
                or not (out / p).parent.resolve().is_relative_to(root)):
            raise FileExistsError(f"{path}: entry {name!r} is not a file inside {out}, {hint}")
    return names


def clear_previous_run(out: Path) -> None:
    """Remove the files the previous demo run wrote in ``out`` (from its manifest) and the
    folders that leaves empty; any other file, e.g. the user's own in ``sequences/``, stays."""
    names = manifest_files(out)  # every entry checked before anything goes
    folders = set()
    for name in names:
        path = out / name
        path.unlink(missing_ok=True)
        folders.update(p for p in path.parents if p != out and p.is_relative_to(out))
    for folder in sorted(folders, key=lambda p: len(p.parts), reverse=True):  # deepest first
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()
    (out / MANIFEST).unlink()


def prepare_output(out: Path, force: bool) -> None:
    """Create ``out``; a non-empty one needs ``force``, and then loses the previous run's files
    only (see :func:`clear_previous_run`)."""
    if out.exists() and any(out.iterdir()):
        if not force:
            raise FileExistsError(f"{out} exists and is not empty; pass --force to replace "
                                  "the files of the previous demo run")
        clear_previous_run(out)
    out.mkdir(parents=True, exist_ok=True)


@dataclass
class StageClock:
    """The stage running now (named if it fails), the seconds of each finished stage, and
    the manifest of ``out`` brought up to date after each stage."""

    out: Path
    before: set[str]
    current: str = "setup"
    timings: dict[str, float] = field(default_factory=dict)

    @contextmanager
    def stage(self, name: str):
        self.current = name
        t0 = time.perf_counter()
        yield
        self.timings[name] = time.perf_counter() - t0
        write_manifest(self.out, self.before)

