"""Runs held against each other: statuses exactly, numbers (in messages too) to rounding level.

A run's message may embed numbers computed on the way (a Newton residual, a time): two computations
of the same run (a batch and its runs one by one) can print ``residual 1.27e-13 mm`` and ``residual
3.93e-14 mm`` for the same ending. :func:`same_message` compares the text around the numbers exactly
and the numbers with a tolerance.
"""

from __future__ import annotations

import math
import re

#: A number as the messages print them: optional sign, digits with an optional fraction, optional exponent.
_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def same_message(a: str, b: str, *, rel: float = 1e-6, abs_tol: float = 1e-9) -> bool:
    """Whether two messages have the same text between their numbers and the same numbers to ``rel``
    relative or ``abs_tol`` absolute (a residual at rounding level, 1e-13 against 4e-14, is the same)."""
    if _NUMBER.split(a) != _NUMBER.split(b):
        return False
    return all(math.isclose(float(x), float(y), rel_tol=rel, abs_tol=abs_tol)
               for x, y in zip(_NUMBER.findall(a), _NUMBER.findall(b), strict=True))


def assert_same_ending(a, b) -> None:
    """Two results (:class:`~bvs_theory.engine.results.SimResult`) end alike: status and start-up failure
    exactly, the message by :func:`same_message`, the convergence time to 1e-9 s."""
    assert (a.status, a.failed_at_start) == (b.status, b.failed_at_start), (a.message, b.message)
    assert same_message(a.message, b.message), (a.message, b.message)
    assert (a.time_to_converge_s is None) == (b.time_to_converge_s is None), (a.time_to_converge_s,
                                                                               b.time_to_converge_s)
    if a.time_to_converge_s is not None:
        assert math.isclose(a.time_to_converge_s, b.time_to_converge_s, rel_tol=0, abs_tol=1e-9)
