"""Decoding: the value one message stands for, in time and memory linear in its length.

`loads` builds only the types of the encoding (and `Opaque`), so a message from an
untrusted worker can at worst be wrong, never run code in the grader. It rejects
anything else with a `ProtocolError`: bad JSON, an unknown tag, a payload of the wrong
shape, nesting deeper than MAX_DEPTH, a line over MAX_MESSAGE_BYTES; and what would make
its time or memory grow faster than the line (keys built to share a hash value, arrays
far larger than the message, unsized string dtypes, ints too long to convert in linear
time). numpy is imported only when an array is decoded.
"""

import base64
import itertools
import json
import math
import sys

from .values import (
    ARRAY_BYTES_FREE,
    ARRAY_BYTES_PER_BYTE,
    ARRAY_KINDS,
    MAX_DEPTH,
    MAX_DTYPE_CHARS,
    MAX_INT_DIGITS,
    MAX_MESSAGE_BYTES,
    MAX_SHARED_HASH,
    Opaque,
    ProtocolError,
    Table,
    looks_like_tag,
)

_HASH_MODULUS = sys.hash_info.modulus  # ints below it are their own hash


class _Budget:
    """What the numpy arrays of one message may still allocate, in bytes."""

    __slots__ = ("left",)

    def __init__(self, message_bytes):
        self.left = ARRAY_BYTES_PER_BYTE * message_bytes + ARRAY_BYTES_FREE

    def spend(self, nbytes, what):
        """Take `nbytes` for `what`, or raise ProtocolError (before anything is allocated)."""
        if nbytes > self.left:
            raise ProtocolError(
                f"{what} would take {nbytes} bytes, more than the {self.left} bytes left for the arrays of this message"
            )
        self.left -= nbytes


def loads(line):
    """The value one line of JSON bytes (or str) stands for; ProtocolError when it is malformed.

    Its time is linear in len(line), and its peak memory under 32 bytes per byte of the
    line plus what the arrays may take (see `decode` for the limits that ensure both)."""
    if len(line) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"a message of {len(line)} bytes is over the limit of {MAX_MESSAGE_BYTES} bytes")
    try:
        data = json.loads(line, parse_constant=_reject_constant, parse_float=_parse_float, parse_int=_int_parser())
    except ProtocolError:
        raise
    except (ValueError, RecursionError) as error:  # JSONDecodeError, bad UTF-8, an int too long
        raise ProtocolError(f"not a JSON line: {error}"[:300]) from None
    try:
        return decode(data, 0, _Budget(len(line)))
    except RecursionError:  # only when loads itself is called from very deep in the stack
        raise ProtocolError("the message is nested too deeply to decode here") from None


def _reject_constant(name):
    raise ProtocolError(f"the JSON literal {name} is not allowed (non-finite floats are tagged)")


def _parse_float(text):
    number = float(text)
    if not math.isfinite(number):
        raise ProtocolError(f"the number {text[:40]} is out of range")
    return number


def _int_parser():
    """None (json's own int) while the interpreter refuses ints of over MAX_INT_DIGITS digits,
    as it does by default; else a parser that refuses them itself."""
    return None if 0 < sys.get_int_max_str_digits() <= MAX_INT_DIGITS else _parse_int


def _parse_int(text):
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise ProtocolError(f"an int of {len(text)} digits is too long")
    return int(text)


def decode(data, depth=0, budget=None):
    """The value a JSON-ready structure stands for (the inverse of `encode`).

    `data` is used up: its lists and plain dicts are reused for the value (`loads` and
    `encode` make fresh ones), so decoding needs little memory beyond that of `data`.
    Besides what does not follow the encoding, a ProtocolError refuses what would cost
    more than linear time or memory: nesting deeper than MAX_DEPTH; a $set, $frozenset,
    $map or $table with more than MAX_SHARED_HASH keys of one hash; arrays needing more
    bytes than `budget` has left (by default, a MAX_MESSAGE_BYTES message's budget); a
    dtype without a size or with a name over MAX_DTYPE_CHARS characters.
    """
    budget = _Budget(MAX_MESSAGE_BYTES) if budget is None else budget
    if depth > MAX_DEPTH:
        raise ProtocolError(f"the message is nested deeper than {MAX_DEPTH} levels")
    if data is None or isinstance(data, (bool, int, str)):
        return data
    if isinstance(data, float):
        if not math.isfinite(data):
            raise ProtocolError("a non-finite float must be tagged")
        return data
    if isinstance(data, list):
        for index, item in enumerate(data):
            data[index] = decode(item, depth + 1, budget)
        return data
    if isinstance(data, dict):
        if looks_like_tag(data):
            ((tag, payload),) = data.items()
            decoder = _DECODERS.get(tag)
            if decoder is None:
                raise ProtocolError(f"unknown tag {tag[:40]!r}")
            return decoder(payload, depth + 1, budget)
        for key, item in data.items():  # replacing values (not keys) is safe while iterating
            data[_expect(key, str, "a dict key")] = decode(item, depth + 1, budget)
        return data
    raise ProtocolError(f"unexpected JSON value of type {type(data).__name__}")


def _expect(value, kinds, what):
    """`value` if it is one of `kinds` (a bool does not count as an int here)."""
    kinds = kinds if isinstance(kinds, tuple) else (kinds,)
    if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
        raise ProtocolError(f"{what} has the wrong type ({type(value).__name__})")
    return value


def _has_keys(payload, keys):
    """Whether `payload` is a dict with exactly the names `keys` (a set)."""
    return isinstance(payload, dict) and payload.keys() == keys


def _distinct(keys, values, what):
    """A dict of each of `keys` to the value beside it in `values`, the last value of a key
    kept; ProtocolError for an unhashable key or when more than MAX_SHARED_HASH distinct
    keys share one hash value (each new key is compared with at most that many: linear time)."""
    result, shared = {}, {}
    for key, value in zip(keys, values):
        try:
            digest = hash(key) % _HASH_MODULUS  # an int below the modulus: its own hash, so `shared` is fast
        except TypeError:
            raise ProtocolError(f"{what} is not hashable ({type(key).__name__})") from None
        size = len(result)
        result[key] = value
        if len(result) > size:
            shared[digest] = count = shared.get(digest, 0) + 1
            if count > MAX_SHARED_HASH:
                raise ProtocolError(f"more than {MAX_SHARED_HASH} {what}s of one container share a hash value")
    return result


_NON_FINITE = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


def _decode_float(payload, depth, budget):
    if not isinstance(payload, str) or payload not in _NON_FINITE:
        raise ProtocolError(f"$float must be one of {sorted(_NON_FINITE)}")
    return _NON_FINITE[payload]


def _real(data, what):
    """A real number: a JSON number or a tagged non-finite float."""
    if isinstance(data, dict) and len(data) == 1 and "$float" in data:
        return _decode_float(data["$float"], 0, None)
    try:
        return float(_expect(data, (int, float), what))
    except OverflowError:  # an int past the largest float
        raise ProtocolError(f"{what} is too large for a float") from None


# The decoders of containers call `decode` from a plain loop, so that each level of
# nesting takes three Python frames and MAX_DEPTH levels stay far from the recursion limit.


def _decoded_items(payload, depth, budget, what):
    """The list payload of `what` with each item decoded (in place)."""
    items = _expect(payload, list, what)
    for index, item in enumerate(items):
        items[index] = decode(item, depth, budget)
    return items


def _decoded_pairs(payload, depth, budget, what):
    """The decoded keys and the decoded values (two lists) of a $map or $table payload."""
    keys, values = [], []
    for pair in _expect(payload, list, what):
        if not isinstance(pair, list) or len(pair) != 2:
            raise ProtocolError(f"each {what} entry must be a [key, value] pair")
        keys.append(decode(pair[0], depth, budget))
        values.append(decode(pair[1], depth, budget))
    return keys, values


def _decode_tuple(payload, depth, budget):
    return tuple(_decoded_items(payload, depth, budget, "$tuple"))


def _decode_map(payload, depth, budget):
    return _distinct(*_decoded_pairs(payload, depth, budget, "$map"), "$map key")


def _decode_table(payload, depth, budget):
    return Table(_distinct(*_decoded_pairs(payload, depth, budget, "$table"), "$table key"))


def _decode_set(payload, depth, budget):
    return set(_distinct(_decoded_items(payload, depth, budget, "$set"), itertools.repeat(None), "$set item"))


def _decode_frozenset(payload, depth, budget):
    items = _decoded_items(payload, depth, budget, "$frozenset")
    return frozenset(_distinct(items, itertools.repeat(None), "$frozenset item"))


def _decode_complex(payload, depth, budget):
    if not isinstance(payload, list) or len(payload) != 2:
        raise ProtocolError("$complex must be [re, im]")
    return complex(_real(payload[0], "a $complex part"), _real(payload[1], "a $complex part"))


def _decode_bytes(payload, depth, budget):
    try:
        return base64.b64decode(_expect(payload, str, "$bytes"), validate=True)
    except ValueError:
        raise ProtocolError("$bytes is not valid base64") from None


def _decode_opaque(payload, depth, budget):
    if not _has_keys(payload, {"type", "repr"}):
        raise ProtocolError('$opaque must be {"type": ..., "repr": ...}')
    return Opaque(_expect(payload["type"], str, "$opaque type"), _expect(payload["repr"], str, "$opaque repr"))


def _dtype(numpy, name):
    """The numpy dtype `name` stands for, if it is one of the kinds that travel with a size."""
    if len(_expect(name, str, "a dtype")) > MAX_DTYPE_CHARS:
        raise ProtocolError(f"a dtype name of {len(name)} characters is too long")
    try:
        dtype = numpy.dtype(name)
    except Exception:  # numpy's parser raises TypeError, ValueError, SyntaxError...
        raise ProtocolError(f"unknown dtype {name!r}") from None
    if dtype.kind not in ARRAY_KINDS or dtype.fields is not None or dtype.subdtype is not None:
        raise ProtocolError(f"dtype {name!r} is not allowed")
    if dtype.itemsize == 0:  # "U": numpy would size it by the longest element, at every element
        raise ProtocolError(f"dtype {name!r} has no size")
    return dtype


def _decode_scalar(payload, depth, budget):
    import numpy

    if not _has_keys(payload, {"dtype", "value"}):
        raise ProtocolError('$scalar must be {"dtype": ..., "value": ...}')
    dtype = _dtype(numpy, payload["dtype"])
    if dtype.kind == "O":
        raise ProtocolError("a $scalar cannot have dtype object")
    budget.spend(dtype.itemsize, f"a $scalar of dtype {dtype.str}")
    return _to_array(numpy, [_element(numpy, dtype, payload["value"], depth, budget)], dtype)[0]


def _element(numpy, dtype, data, depth, budget):
    """One array element, checked against the kind (and a string's length against the size) of `dtype`."""
    kind = dtype.kind
    if kind == "O":
        return decode(data, depth, budget)
    if kind == "b":
        return _expect(data, bool, "a bool element")
    if kind in "iu":
        return _expect(data, int, "an integer element")
    if kind == "U":
        if len(_expect(data, str, "a string element")) > dtype.itemsize // 4:
            raise ProtocolError(f"a string element of {len(data)} characters does not fit dtype {dtype.str}")
        return data
    if kind == "c" and isinstance(data, dict) and len(data) == 1 and "$complex" in data:
        return _decode_complex(data["$complex"], depth, budget)
    return _real(data, "a number element")  # kinds "f" and "c"


def _decode_array(payload, depth, budget):
    import numpy

    if not _has_keys(payload, {"data", "dtype", "shape"}):
        raise ProtocolError('an array must be {"dtype": ..., "shape": ..., "data": ...}')
    dtype = _dtype(numpy, payload["dtype"])
    shape = _expect(payload["shape"], list, "an array shape")
    if len(shape) > 32 or not all(type(n) is int and 0 <= n <= MAX_MESSAGE_BYTES for n in shape):
        raise ProtocolError(f"an array shape must be a list of at most 32 integers from 0 to {MAX_MESSAGE_BYTES}")
    count = math.prod(shape)
    if count > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"an array of shape {shape} is too large")
    budget.spend(count * dtype.itemsize, f"an array of shape {shape} and dtype {dtype.str}")
    elements = []
    _flatten(payload["data"], shape, 0, elements)
    for index, item in enumerate(elements):
        elements[index] = _element(numpy, dtype, item, depth + len(shape), budget)
    try:
        return _to_array(numpy, elements, dtype).reshape(shape)
    except ValueError as error:  # a shape with a 0 whose other sizes multiply past what numpy can index
        raise ProtocolError(f"an array of shape {shape} cannot be made: {error}"[:200]) from None


def _to_array(numpy, elements, dtype):
    """A flat array of `elements`; object arrays are filled one by one so lists stay elements."""
    if dtype.kind == "O":
        array = numpy.empty(len(elements), dtype=object)
        for index, element in enumerate(elements):
            array[index] = element
        return array
    try:
        return numpy.array(elements, dtype=dtype)
    except (OverflowError, ValueError) as error:
        raise ProtocolError(f"an element does not fit dtype {dtype.str}: {error}"[:200]) from None


def _flatten(data, shape, axis, out):
    """Move the elements of nested lists `data` to the end of `out`, checking they have
    exactly `shape[axis:]`. The innermost lists are left empty, so that `out` alone holds
    the elements and each is freed when its decoded value replaces it."""
    if axis == len(shape):
        out.append(data)
        return
    if not isinstance(data, list) or len(data) != shape[axis]:
        raise ProtocolError("the array data does not have the shape it claims")
    if axis == len(shape) - 1:
        out.extend(data)
        data.clear()
        return
    for item in data:
        _flatten(item, shape, axis + 1, out)


_DECODERS = {
    "$float": _decode_float,
    "$tuple": _decode_tuple,
    "$map": _decode_map,
    "$set": _decode_set,
    "$frozenset": _decode_frozenset,
    "$complex": _decode_complex,
    "$bytes": _decode_bytes,
    "$scalar": _decode_scalar,
    "$ndarray": _decode_array,
    "$tensor": _decode_array,
    "$opaque": _decode_opaque,
    "$table": _decode_table,
}
