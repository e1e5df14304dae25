"""The property every parser must have, and strategies that mutate valid files.

Property: a parser given any input returns a valid result or raises a named error (a
:class:`rig.errors.RigError`, :class:`calibration.CalibrationError` or
:class:`guidance.GuidanceError` subclass), never another exception, and never hangs (each
example has :data:`TIME_LIMIT` CPU seconds; inputs are a few hundred bytes).
"""

from __future__ import annotations

import copy
import json
import signal
from contextlib import contextmanager

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibration import CalibrationError
from guidance import GuidanceError
from rig.errors import RigError

NAMED = (RigError, CalibrationError, GuidanceError)
#: CPU seconds one example may take before it counts as a hang (CPU, not wall time: a machine
#: busy with other work must not turn a slow example into a hang).
TIME_LIMIT = 5.0
#: Wall seconds an example may wait (a hang that blocks instead of computing).
WALL_LIMIT = 120.0
#: The two budgets: 200 examples in the default run, 10,000 in the slow one.
BUDGETS = [pytest.param("fuzz", id="200"),
           pytest.param("fuzz-slow", id="10000", marks=pytest.mark.slow)]

#: Values that break parsers: non-finite, huge, negative, empty, of another type.
NASTY = ["nan", "NaN", "inf", "-inf", ".inf", "1e308", "1e400", "-1", "0", "-0", "1e-320",
         "99999999999999999999999", "[]", "{}", "[[]]", "true", "null", '""', "''", "[1, 2]",
         "x", "2OO", ",", ":", "\n", "\t", "#", "\x00", "é", "[[[[[[[[", "}}}}", "- -", "%YAML"]


class Hang(Exception):
    """An example computed longer than :data:`TIME_LIMIT` or waited past :data:`WALL_LIMIT`."""


@contextmanager
def time_limit(seconds: float = TIME_LIMIT, wall: float = WALL_LIMIT):
    def _cpu(signum, frame):
        raise Hang(f"no answer within {seconds} s of CPU time")

    def _wall(signum, frame):
        raise Hang(f"no answer within {wall} s")

    old_prof = signal.signal(signal.SIGPROF, _cpu)
    old_alrm = signal.signal(signal.SIGALRM, _wall)
    signal.setitimer(signal.ITIMER_PROF, seconds)
    signal.setitimer(signal.ITIMER_REAL, wall)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGPROF, old_prof)
        signal.signal(signal.SIGALRM, old_alrm)


def check_parser(profile: str, strategy, parse, valid=None, max_examples: int | None = None
                 ) -> None:
    """Run ``parse`` on examples of ``strategy`` under ``profile``; see the module docstring.

    ``valid(result)`` asserts what an accepted input must give.  ``max_examples`` caps the
    profile's budget for parsers whose examples are slow (a bag written and read each).
    """
    base = settings.get_profile(profile)
    budget = base.max_examples if max_examples is None else min(base.max_examples,
                                                                 max_examples)

    @settings(base, max_examples=budget)
    @given(strategy)
    def run(data):
        with time_limit():
            try:
                result = parse(data)
            except NAMED:
                return
        if valid is not None:
            valid(result)

    run()


# -- text mutations ----------------------------------------------------------------------

_piece = st.one_of(st.sampled_from(NASTY), st.text(max_size=12),
                   st.integers(-10**6, 10**6).map(str),
                   st.floats(allow_nan=True, allow_infinity=True).map(repr))


@st.composite
def mutated_text(draw, seed: str, max_ops: int = 4) -> str:
    """``seed`` with up to ``max_ops`` edits: a span replaced, deleted or duplicated, a piece
    inserted, the text cut short."""
    text = seed
    for _ in range(draw(st.integers(1, max_ops))):
        i = draw(st.integers(0, len(text)))
        j = draw(st.integers(i, min(len(text), i + 24)))
        op = draw(st.sampled_from(["replace", "insert", "delete", "duplicate", "cut"]))
        if op == "replace":
            text = text[:i] + draw(_piece) + text[j:]
        elif op == "insert":
            text = text[:i] + draw(_piece) + text[i:]
        elif op == "delete":
            text = text[:i] + text[j:]
        elif op == "duplicate":
            text = text[:j] + text[i:j] + text[j:]
        else:
            text = text[:i]
    return text


def file_contents(seed: str):
    """Mutated text of ``seed``, and now and then bytes that are no UTF-8 at all."""
    return st.one_of(mutated_text(seed).map(lambda t: t.encode("utf-8", "surrogatepass")),
                     st.binary(max_size=64).map(lambda b: seed.encode()[:40] + b))


# -- JSON mutations ----------------------------------------------------------------------

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats()
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                max_size=4),
    max_leaves=8)


def _nodes(doc, path=()):
    yield path
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _nodes(v, (*path, k))
    elif isinstance(doc, list):
        for k, v in enumerate(doc[:6]):  # the first rows of a long list suffice
            yield from _nodes(v, (*path, k))


@st.composite
def mutated_json(draw, seed_doc, max_ops: int = 3) -> str:
    """``seed_doc`` with up to ``max_ops`` of its nodes replaced by other JSON values or
    removed, as text (NaN and Infinity written as Python's json does)."""
    doc = copy.deepcopy(seed_doc)
    for _ in range(draw(st.integers(1, max_ops))):
        paths = list(_nodes(doc))
        path = draw(st.sampled_from(paths))
        if not path:
            doc = draw(json_values)
            continue
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        if draw(st.booleans()) and isinstance(parent, dict | list) and len(parent) > 0:
            del parent[path[-1]]
        else:
            parent[path[-1]] = draw(json_values)
    return json.dumps(doc)


#: Nesting depths tried: about the readers' limit (:data:`rig.io.jsontext.MAX_DEPTH`), and
#: far beyond (a registration nested 100,000 deep raised a RecursionError).
DEPTHS = [2, 63, 64, 65, 1000, 100_000]
_SENTINEL = "\x00deep\x00"


@st.composite
def deeply_nested(draw, seed_doc) -> str:
    """``seed_doc`` with one node (or the whole) replaced by a value nested in arrays or
    objects :data:`DEPTHS` deep, as text."""
    doc = copy.deepcopy(seed_doc)
    paths = list(_nodes(doc))
    path = draw(st.sampled_from(paths))
    if not path:
        doc = _SENTINEL
    else:
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        parent[path[-1]] = _SENTINEL
    depth = draw(st.sampled_from(DEPTHS))
    opener, closer = draw(st.sampled_from([("[", "]"), ('{"a": ', "}"), ("[1, ", "]")]))
    inner = json.dumps(draw(json_values))
    return json.dumps(doc).replace(json.dumps(_SENTINEL), opener * depth + inner + closer * depth)


def json_contents(seed_doc):
    """Tree mutations of ``seed_doc`` (values of other types, nodes removed, nesting
    :data:`DEPTHS` deep) and text mutations of its JSON, as bytes."""
    text = json.dumps(seed_doc)
    return st.one_of(mutated_json(seed_doc).map(str.encode), file_contents(text),
                     deeply_nested(seed_doc).map(str.encode))


def is_finite(*values) -> bool:
    """Every number of ``values`` (scalars or nested sequences) is finite."""
    return all(bool(np.all(np.isfinite(np.asarray(v, float)))) for v in values)
