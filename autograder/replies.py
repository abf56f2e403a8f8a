"""What a reply must be: the checks a session runs on every value a notebook returns.

A student's worker is an adversary: its code can reach the worker's own server and answer
requests itself. So every request a hidden test makes states what its reply must be (a
`Returns`), and the session checks the reply against it before the test sees it. A reply
that fails its check is a `BadReply` (see errors): the part's status is "error", and its message says
what came back. The checks are small and reusable:

    agent.calls("get_action", [(state,)] * 1000, returns=valid_action(mdp.actions(state)))
    agent.call("q_value", state, action, returns=FINITE_NUMBER)
    session.function("draw_samples", ..., returns=list_of(20000, FINITE_NUMBER))
    agent.call("incorporate_feedback", *step, returns=ANYTHING)   # the result is not used

Each check costs time linear in the size of the value it checks (at most a few passes),
and every message shows at most a few hundred characters of it.
"""

from __future__ import annotations

import math
import numbers
import reprlib
from dataclasses import dataclass
from typing import Any, Callable, Iterable

# How much of a value a message shows (reprlib cuts long lists, strings and nesting).
_SHOWN = reprlib.Repr()
_SHOWN.maxlist = _SHOWN.maxtuple = _SHOWN.maxdict = _SHOWN.maxset = 8
_SHOWN.maxstring = _SHOWN.maxother = 80
_SHOWN.maxlevel = 3


def shown(value: Any) -> str:
    """`value` as a message shows it: its repr, cut to a few hundred characters at most."""
    try:
        return _SHOWN.repr(value)[:300]
    except Exception:  # a decoded reply is plain data, but a kernel session's may be anything
        return f"a {type(value).__name__}"


@dataclass(frozen=True)
class Returns:
    """What a request must return.

    what: the expected reply in words, as it ends "... returned X, which is not <what>".
    accepts: whether a reply is that; it must not raise, and must take time linear in the
        size of the reply.
    """

    what: str
    accepts: Callable[[Any], bool]


def is_finite_number(value: Any) -> bool:
    """A real, finite number: a Python or numpy int or float, or a 0-d array of one (a 0-d
    torch tensor arrives as one), so `float(value)` is the number; a bool is not a number here."""
    kind = type(value)
    if kind is float:  # the common case first: a test may check tens of thousands of them
        return math.isfinite(value)
    if kind is int:
        return True
    if getattr(value, "ndim", None) == 0 and hasattr(value, "item") and getattr(value, "dtype", None) is not None:
        if value.dtype.kind not in "iuf":  # not bool, complex, strings or objects
            return False
        value = value.item()
        kind = type(value)
    return (
        isinstance(value, numbers.Real)
        and not isinstance(value, bool)
        and kind.__name__ != "bool"
        and math.isfinite(value)
    )


ANYTHING = Returns("anything", lambda value: True)
NOTHING = Returns("None", lambda value: value is None)
FINITE_NUMBER = Returns("a finite number", is_finite_number)
INTEGER = Returns("an integer", lambda value: isinstance(value, int) and not isinstance(value, bool))


def same_value(value, allowed) -> bool:
    """Whether `value` is `allowed`: equal and of the same type (so True is not 1, nor 1.0
    1), except that any str holding a string is that string (a numpy str is a str)."""
    if isinstance(allowed, str):
        return isinstance(value, str) and value == allowed
    return type(value) is type(allowed) and value == allowed


def one_of(values: Iterable, what: str | None = None) -> Returns:
    """One of `values` (see `same_value`).

    what: the values in words (default "one of [...]")."""
    allowed = list(values)

    def accepts(value) -> bool:
        return any(same_value(value, x) for x in allowed)

    return Returns(what or f"one of {allowed!r}", accepts)


def valid_action(actions: Iterable) -> Returns:
    """One of the valid `actions` of a state."""
    actions = list(actions)
    return one_of(actions, f"one of the valid actions {actions!r} there")


def canonical(value, values: Iterable):
    """The one of `values` that `value` is (see `same_value`), as the grader spells it: a
    numpy str answered for "walk" becomes "walk". `value` must be one of them."""
    return next(x for x in values if same_value(value, x))


def list_of(length: int, each: Returns = ANYTHING) -> Returns:
    """A list (or tuple, or 1-D array) of exactly `length` items, each accepted by `each`."""

    def accepts(value) -> bool:
        items = _items(value, ndim=1)
        return items is not None and len(items) == length and all(each.accepts(x) for x in items)

    of = "" if each is ANYTHING else f", each {each.what}"
    return Returns(f"a list of {length} items{of}", accepts)


def matrix_of(rows: int, columns: int, each: Returns = FINITE_NUMBER) -> Returns:
    """A list (or array) of `rows` rows of `columns` items each, every item accepted by `each`."""
    row = list_of(columns, each)

    def accepts(value) -> bool:
        items = _items(value, ndim=2)
        return items is not None and len(items) == rows and all(row.accepts(r) for r in items)

    return Returns(f"a {rows} x {columns} matrix of items, each {each.what}", accepts)


def record(fields: dict[str, Returns]) -> Returns:
    """A dict with (at least) these keys, each value accepted by its field's check."""

    def accepts(value) -> bool:
        return isinstance(value, dict) and all(
            name in value and check.accepts(value[name]) for name, check in fields.items()
        )

    described = ", ".join(f"{name!r}: {check.what}" for name, check in fields.items())
    return Returns(f"a dict {{{described}}}", accepts)


def dict_of(each: Returns) -> Returns:
    """A dict (any keys) whose every value `each` accepts."""
    return Returns(
        f"a dict whose values are each {each.what}",
        lambda value: isinstance(value, dict) and all(each.accepts(x) for x in value.values()),
    )


def _items(value, ndim: int) -> list | tuple | None:
    """The items of a list, a tuple or an `ndim`-dimensional array (numpy arrays and torch
    tensors arrive as numpy arrays), else None."""
    if isinstance(value, (list, tuple)):
        return value
    if getattr(value, "ndim", None) == ndim and hasattr(value, "tolist"):
        return value.tolist()
    return None
