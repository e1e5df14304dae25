"""One camera's frames are all of one size: checked from the files' headers, or after decoding;
and the frames a run leaves out (:class:`LeftOut`: ``--exclude``, ``--skip-odd-sizes``).

One frame of another size than the others is refused, named, before it is searched for the
board (:func:`header_sizes`, from :func:`rig.io.imageheader.image_size_from_header`), or
after decoding for formats whose header is not read; with ``--skip-odd-sizes`` such image
files are left out instead, each named with its size (:meth:`LeftOut.frames`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rig.errors import ImageSizeError, SequenceError
from rig.io.frames import CameraFrames
from rig.io.imageheader import image_size_from_header

__all__ = ["LeftOut", "check_one_size", "header_sizes", "odd_sizes_error", "odd_sizes"]


def check_one_size(names, sizes, what: str = "images") -> tuple[int, int]:
    """The one image size of a camera's frames, or an error naming every odd frame.

    Parameters
    ----------
    names : list of str
    sizes : list of (int, int) or None
        ``(width, height)`` per frame; None (unknown) is skipped.

    Returns
    -------
    (int, int)
        The size most frames have.

    Raises
    ------
    ImageSizeError
        Listing the frames of another size than the most common one, by name.
    """
    common, odd, n = odd_sizes(names, sizes)
    if odd:
        raise odd_sizes_error(odd, n, common, what)
    return common


def odd_sizes(names, sizes) -> tuple[tuple[int, int], list, int]:
    """``(most common size, [(name, size)] of the others, frames of known size)``; sizes as
    :func:`check_one_size`'s (None: unknown, skipped)."""
    known = [(n, tuple(sz)) for n, sz in zip(names, sizes, strict=True) if sz is not None]
    if not known:
        return (0, 0), [], 0
    counts: dict[tuple[int, int], int] = {}
    for _, sz in known:
        counts[sz] = counts.get(sz, 0) + 1
    common = max(counts, key=lambda sz: (counts[sz], -list(counts).index(sz)))
    return common, [(n, sz) for n, sz in known if sz != common], len(known)


def odd_sizes_error(odd, n: int, common: tuple[int, int], what: str) -> ImageSizeError:
    """The one message of :func:`check_one_size`: ``odd`` is ``[(name, (w, h))]`` among ``n``
    frames of size ``common``."""
    listed = ", ".join(f"{name} ({w}×{h})" for name, (w, h) in odd[:20])
    more = f" and {len(odd) - 20} more" if len(odd) > 20 else ""
    return ImageSizeError(
        f"{len(odd)} of {n} {what} differ in size from the other {common[0]}×{common[1]} "
        f"ones: {listed}{more}; one camera's images must all have the same size: move these "
        "files out of the input (or resize them) and run again, or pass --skip-odd-sizes to "
        "leave them out")


def header_sizes(cam: CameraFrames, side: str, frames) -> tuple[tuple[int, int], int] | None:
    """The size the image files of ``cam`` declare in their headers, and how many declare
    one (:func:`check_one_size`: every odd file named, before anything is decoded); frames
    of a format whose header is not read are checked after decoding
    (:func:`rig.detection.workers.detect_pair`).
    """
    if cam.kind != "images":
        return None
    sizes = [image_size_from_header(cam.paths[i]) for i in frames]
    size = check_one_size([str(cam.paths[i]) for i in frames], sizes, f"{side} images")
    n = sum(s is not None for s in sizes)
    return (size, n) if n else None


@dataclass(frozen=True)
class LeftOut:
    """The frames a run leaves out, each with its reason (listed among the rejected frames).

    Attributes
    ----------
    exclude : tuple of str
        ``--exclude``: frames by 0-based number (the index into the sorted inputs, with or
        without the ``#`` of the labels) or by name (the file name, or the whole name as
        :meth:`rig.io.frames.CameraFrames.name` gives it), as the summary and the report label
        their views (:func:`rig.report.data.view_label`).
    odd_sizes : bool
        ``--skip-odd-sizes``: image files of another size than most are left out, not refused.
    """

    exclude: tuple[str, ...] = ()
    odd_sizes: bool = False

    def excluded(self, names: list) -> dict[int, str]:
        """``{frame: reason}`` of ``--exclude``; ``names``: each frame's names (a str, or a
        tuple of the left and right ones).

        Raises
        ------
        SequenceError
            A number or name that matches no frame (named, with the frames' range).
        """
        out = {}
        for token in self.exclude:
            token = token.strip()
            number = token[1:] if token.startswith("#") else token
            if number.isdigit():
                hits = [int(number)] if int(number) < len(names) else []
            else:
                hits = [i for i, n in enumerate(names)
                        if any(token in (str(x), Path(str(x)).name)
                               for x in ((n,) if isinstance(n, str) else n))]
            if not hits:
                raise SequenceError(f"--exclude {token}: no frame has that number "
                                    f"(0..{len(names) - 1}) or name; give a view's # or file "
                                    "name as the summary and the report's per-view chart "
                                    "label it")
            out.update({i: f"left out by --exclude {token}" for i in hits})
        return out

    def frames(self, names: list, sizes: list, what: str = "images") -> dict[int, str]:
        """``{frame: reason}`` of the frames of another size than most (``sizes``: each
        frame's ``(width, height)`` or None) with ``odd_sizes``; without it, refused as
        :func:`check_one_size` does."""
        if not self.odd_sizes:
            check_one_size(names, sizes, what)
            return {}
        common, odd, _ = odd_sizes(names, sizes)
        odd_names = {n: sz for n, sz in odd}
        return {i: f"{odd_names[n][0]}×{odd_names[n][1]}, not the {common[0]}×{common[1]} of "
                   "the others: left out by --skip-odd-sizes"
                for i, n in enumerate(names) if n in odd_names}

    def pairs(self, src, n_pairs: int, done: dict) -> dict[int, str]:
        """``{pair: reason}`` of a stereo source's first ``n_pairs`` (not those of ``done``):
        ``--exclude`` by number or either camera's name, ``--skip-odd-sizes`` by the image
        files' headers."""
        out = self.excluded([(src.left.name(i), src.right.name(i)) for i in range(n_pairs)])
        if self.odd_sizes:
            for side, cam in (("left", src.left), ("right", src.right)):
                if cam.kind == "images":
                    frames = [i for i in range(n_pairs) if i not in done]
                    odd = self.frames([cam.name(i) for i in frames],
                                      [image_size_from_header(cam.paths[i]) for i in frames])
                    out.update({frames[k]: f"{side}: {r}" for k, r in odd.items()})
        return out
