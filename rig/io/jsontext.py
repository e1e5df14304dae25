"""JSON text read with a bound on its nesting, for every JSON file the application reads.

Python's ``json`` recurses once per level: a registration nested 100,000 deep ended in a
``RecursionError`` (a traceback), and a document a few hundred deep passes the parser only
to overflow a later recursive walk.  No file of this tool nests deeper than a handful of
levels, so :func:`loads` refuses more than :data:`MAX_DEPTH` as a
``json.JSONDecodeError`` at the bracket that goes too deep: every reader already turns
that into its own one-line error naming the file.
"""

from __future__ import annotations

import json
import re

import numpy as np

__all__ = ["MAX_DEPTH", "json_depth", "loads"]

#: Deepest nesting of arrays and objects accepted (rig files nest 4 deep, caches 5).
MAX_DEPTH = 64
_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)


def json_depth(text: str) -> tuple[int, int]:
    """``(depth, position)``: the deepest nesting of ``[``/``{`` outside strings, and where
    it is first reached (-1 for a text without brackets).

    Linear and vectorized (a regular expression, a cumulative sum): 0.1 s for a 4 MB
    detection cache, which ``json`` parses in 1 s.  Unbalanced text reads as it comes:
    the parser then says what is wrong.
    """
    if "[" not in text and "{" not in text:
        return 0, -1
    # strings are blanked to the same length so that positions stay those of the text
    bare = _STRING.sub(lambda m: " " * len(m.group()), text)
    codes = np.frombuffer(bare.encode("utf-32-le"), dtype=np.uint32)
    step = np.zeros(len(codes), dtype=np.int64)
    step[(codes == ord("[")) | (codes == ord("{"))] = 1
    step[(codes == ord("]")) | (codes == ord("}"))] = -1
    level = np.cumsum(step)
    at = int(np.argmax(level))
    return int(level[at]), at


def loads(text: str):
    """``json.loads(text)`` for text nested at most :data:`MAX_DEPTH` deep.

    Raises
    ------
    json.JSONDecodeError
        Invalid JSON, or nested deeper (the message says so, at the bracket's position).
    """
    depth, at = json_depth(text)
    if depth > MAX_DEPTH:
        raise json.JSONDecodeError(
            f"nested too deeply ({depth} levels; a file of this tool has at most {MAX_DEPTH})",
            text, at)
    return json.loads(text)
