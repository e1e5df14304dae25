"""TOML text read with a bound on its nesting, for every TOML file the application reads
(board files, the demo's scenario).

Python's ``tomllib`` recurses once per level of nested arrays and inline tables: a file
nested 100,000 deep ended in a ``RecursionError`` (a traceback).  No file of this tool
nests deeper than two levels, so :func:`loads` turns that into ``tomllib.TOMLDecodeError``,
which every reader already reports as its own one-line error naming the file.
"""

from __future__ import annotations

import tomllib

__all__ = ["loads"]


def loads(text: str) -> dict:
    """``tomllib.loads(text)``, refusing a nesting deeper than the interpreter can parse.

    Raises
    ------
    tomllib.TOMLDecodeError
        Invalid TOML, or nested too deeply (the message says so).
    """
    try:
        return tomllib.loads(text)
    except RecursionError:
        raise tomllib.TOMLDecodeError(
            "arrays or inline tables nested too deeply (a board or demo file nests at most "
            "two levels)") from None
