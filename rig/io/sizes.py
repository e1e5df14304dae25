"""One camera's frames are all of one size: checked from the files' headers, or after decoding.

One frame of another size than the others is refused, named, before it is searched for the
board (:func:`header_sizes`, from :func:`rig.io.imageheader.image_size_from_header`), or
after decoding for formats whose header is not read.
"""

from __future__ import annotations

from rig.errors import ImageSizeError
from rig.io.frames import CameraFrames
from rig.io.imageheader import image_size_from_header

__all__ = ["check_one_size", "header_sizes", "odd_sizes_error"]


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
    known = [(n, tuple(sz)) for n, sz in zip(names, sizes, strict=True) if sz is not None]
    if not known:
        return (0, 0)
    counts: dict[tuple[int, int], int] = {}
    for _, sz in known:
        counts[sz] = counts.get(sz, 0) + 1
    common = max(counts, key=lambda sz: (counts[sz], -list(counts).index(sz)))
    odd = [(n, sz) for n, sz in known if sz != common]
    if odd:
        raise odd_sizes_error(odd, len(known), common, what)
    return common


def odd_sizes_error(odd, n: int, common: tuple[int, int], what: str) -> ImageSizeError:
    """The one message of :func:`check_one_size`: ``odd`` is ``[(name, (w, h))]`` among ``n``
    frames of size ``common``."""
    listed = ", ".join(f"{name} ({w}×{h})" for name, (w, h) in odd[:20])
    more = f" and {len(odd) - 20} more" if len(odd) > 20 else ""
    return ImageSizeError(
        f"{len(odd)} of {n} {what} differ in size from the other {common[0]}×{common[1]} "
        f"ones: {listed}{more}; one camera's images must all have the same size: move these "
        "files out of the input (or resize them) and run again")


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
