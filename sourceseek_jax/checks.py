"""The check language of the configs: each field declares its default, its meaning and the rules its value
must pass (``param``), and ``validate`` runs them.

``validate`` raises ``ValueError("FIELD must be ALLOWED, got VALUE")`` for the
first failure: finite floats first, then each field's own rules, then the
rules against other fields of the same config (``relative``).  Imports
nothing but the standard library.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any


@dataclasses.dataclass(frozen=True)
class Check:
    """A rule one field's value must follow; a failure reads "FIELD must be ALLOWED, got VALUE".

    ``ok(value, config)`` and ``allowed(config)``; a check whose rule involves
    other fields sets ``cross``, and runs after every field has passed its own
    checks (so it may rely on them).
    """

    ok: Callable[[Any, Any], bool]
    allowed: Callable[[Any], str]
    cross: bool = False


def rule(ok: Callable[[Any], bool], allowed: str) -> Check:
    """A rule on the value alone: ``ok(value)``, described as ``allowed``."""
    return Check(lambda v, c: ok(v), lambda c: allowed)


def above(lo: float) -> Check:
    return rule(lambda v: v > lo, f"> {lo:g}")


def at_least(lo: float, integer: bool = False) -> Check:
    return rule(lambda v: v >= lo, f"an integer >= {lo:g}" if integer else f">= {lo:g}")


def within(lo: float, hi: float, left: str = "[", right: str = "]") -> Check:
    """``lo`` to ``hi``; ``left``/``right`` are ``[`` or ``(`` / ``]`` or ``)``."""

    def ok(v):
        return (v >= lo if left == "[" else v > lo) and (v <= hi if right == "]" else v < hi)

    return rule(ok, f"in {left}{lo:g}, {hi:g}{right}")


def one_of(*choices: str) -> Check:
    return rule(lambda v: v in choices, "one of " + ", ".join(choices))


def registered(registry: dict) -> Check:
    """One of ``registry``'s names, read when the check runs (so an entry added later counts)."""
    return Check(lambda v, c: v in registry, lambda c: "one of " + ", ".join(registry))


def positive_ints(allowed: str) -> Check:
    """A non-empty tuple of integers >= 1."""
    return rule(lambda v: len(v) >= 1 and all(x >= 1 for x in v), allowed)


def a_range(lo: float, hi: float, left: str = "[", right: str = "]") -> Check:
    """A per-world range ``(min, max)`` (a single value pins it) with both ends ``lo`` to ``hi`` and min <= max."""
    inside = within(lo, hi, left, right).ok

    def ok(v):
        numbers = isinstance(v, tuple) and all(isinstance(x, float) for x in v)
        return numbers and len(v) == 2 and inside(v[0], None) and inside(v[1], None) and v[0] <= v[1]

    return rule(ok, f"a value or a range MIN,MAX with MIN <= MAX, each in {left}{lo:g}, {hi:g}{right}")


def relative(ok: Callable[[Any, Any], bool], allowed: Callable[[Any], str]) -> Check:
    """A rule against other fields of the same config."""
    return Check(ok, allowed, cross=True)


def no_less_than(other: str) -> Check:
    """At least the value of the config's field ``other``."""
    return relative(lambda v, c: v >= getattr(c, other), lambda c: f">= {other}={getattr(c, other)}")


def param(default, help: str, check: Check | tuple[Check, ...] = ()):
    """A config field: its default, its meaning (shown by ``--help``) and the checks its value must pass."""
    checks = check if isinstance(check, tuple) else (check,)
    return dataclasses.field(default=default, metadata={"help": help, "checks": checks})


def validate(config) -> None:
    """Runs every field's checks: floats finite first, then each field's own rules, then the cross-field ones.

    Raises:
      ValueError: "FIELD must be ALLOWED, got VALUE", for the first failure.
    """
    fields = dataclasses.fields(config)
    for f in fields:
        value = getattr(config, f.name)
        items = value if isinstance(value, tuple) else (value,)
        if any(isinstance(v, float) and not math.isfinite(v) for v in items):
            raise ValueError(
                f"{f.name} must be {'finite' if isinstance(value, tuple) else 'a finite number'}, got {value!r}"
            )
    for cross in (False, True):
        for f in fields:
            value = getattr(config, f.name)
            for check in f.metadata.get("checks", ()):
                if check.cross == cross and not check.ok(value, config):
                    raise ValueError(f"{f.name} must be {check.allowed(config)}, got {value!r}")
