"""Image sizes from file headers, without decoding the pixels.

One 8000×8000 frame in a 640×480 sequence used to be decoded and searched for the board
(31 s, 2.9 GB) before the sizes were compared; its header says how large it is in a few
bytes.  PNG (``IHDR``), JPEG (the ``SOFn`` segment) and BMP are read; other formats give
None and are checked after decoding.
"""

from __future__ import annotations

import struct
from pathlib import Path

__all__ = ["image_size_from_header"]

_PNG = b"\x89PNG\r\n\x1a\n"
#: JPEG start-of-frame markers (SOF0–SOF15 without DHT, JPG and DAC).
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
#: Bytes of a JPEG scanned for its SOF segment at most (EXIF thumbnails come first).
_JPEG_SCAN = 1 << 20


def _jpeg_size(f) -> tuple[int, int] | None:
    pos = 2
    while pos < _JPEG_SCAN:
        f.seek(pos)
        head = f.read(4)
        if len(head) < 4 or head[0] != 0xFF:
            return None
        marker, length = head[1], struct.unpack(">H", head[2:])[0]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker in _SOF:
            body = f.read(5)
            if len(body) < 5:
                return None
            h, w = struct.unpack(">HH", body[1:5])
            return w, h
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            pos += 2  # markers without a length
            continue
        pos += 2 + length
    return None


def image_size_from_header(path: str | Path) -> tuple[int, int] | None:
    """``(width, height)`` of an image file from its header, or None.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    (int, int) or None
        Pixels; None for a format not read here, a damaged header or an unreadable file
        (the decoder then has its say).
    """
    try:
        with open(path, "rb") as f:
            head = f.read(26)
            if head[:8] == _PNG and head[12:16] == b"IHDR":
                w, h = struct.unpack(">II", head[16:24])
                return int(w), int(h)
            if head[:2] == b"\xff\xd8":
                return _jpeg_size(f)
            if head[:2] == b"BM" and len(head) >= 26:
                w, h = struct.unpack("<ii", head[18:26])
                return abs(int(w)), abs(int(h))
    except (OSError, struct.error):
        return None
    return None
