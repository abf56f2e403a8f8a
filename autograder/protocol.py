"""The plain-data encoding spoken between the grader and a student worker.

Every message is one line of strict JSON (no NaN literals, ASCII only). Values that
JSON cannot say directly are *tagged*: a JSON object with exactly one key, and that
key starts with "$". Every other object is a plain dict with string keys.

    None, bool, int, str      as themselves
    float                     finite: a JSON number; nan/inf/-inf: {"$float": "nan"}
    list                      a JSON array
    tuple (and namedtuple)    {"$tuple": [...]}
    dict with str keys        a JSON object (unless it would look like a tag)
    any other dict            {"$map": [[key, value], ...]}
    set, frozenset            {"$set": [...]}, {"$frozenset": [...]}
    complex                   {"$complex": [re, im]}
    bytes, bytearray          {"$bytes": "<base64>"}            (decodes to bytes)
    Table                     {"$table": [[key, value], ...]}     (a function given by its values)
    numpy scalar              {"$scalar": {"dtype": "int64", "value": 3}}
    numpy array               {"$ndarray": {"dtype", "shape", "data": nested lists}}
    torch tensor              {"$tensor": {...the same...}}       (decodes to a numpy array)
    anything else             {"$opaque": {"type": "module.Class", "repr": "<truncated>"}}

Nothing is ever pickled: decoding builds only the types above (and `Opaque`), so a
message from an untrusted worker can at worst be wrong, never run code in the grader.
`loads` rejects anything else with a `ProtocolError`: bad JSON, an unknown tag, a
payload of the wrong shape, nesting deeper than MAX_DEPTH, a line over MAX_MESSAGE_BYTES.
Its time and memory are linear in the line's length whatever the line holds: it also
refuses what would make them grow faster (keys built to share a hash value, arrays far
larger than the message, unsized string dtypes, ints too long to convert in linear time).

This module imports nothing from the project and only the standard library at the
top (numpy is imported when an array is decoded): the sandbox sends its source to
the worker, which cannot import the autograder package, so both sides share this
one copy of the encoding.
"""

import base64
import itertools
import json
import math
import sys

MAX_MESSAGE_BYTES = 8 * 1024 * 1024
"""The longest line either side accepts, in bytes (newline included)."""

MAX_DEPTH = 100
"""The deepest nesting of containers either side accepts."""

REPR_CHARS = 200
"""How much of an opaque value's repr is kept."""

MAX_INT_BITS = 14_000
"""Larger ints travel as opaque values: about the 4300 digits that int() and str() accept."""

MAX_SHARED_HASH = 8
"""The most keys of one $set, $frozenset, $map or $table that may share a hash value.
Python finds a key by comparing it with every key of the same hash, so n keys of one
hash cost n*n comparisons; the values of a program have a few at most (-1 and -2 share
one), while a message built to be slow has nothing else."""

ARRAY_BYTES_PER_BYTE = 16
"""The numpy arrays and scalars of one message may hold this many bytes per byte of the
message, plus ARRAY_BYTES_FREE. An element takes at least two bytes of the message and
at most 32 bytes of memory (complex256); only strings padded to a wide dtype take more."""

ARRAY_BYTES_FREE = 16 * 1024 * 1024
"""The bytes of arrays any message may hold besides ARRAY_BYTES_PER_BYTE's share."""

MAX_DTYPE_CHARS = 32
"""The longest dtype name accepted ("complex256", "<U100000"); numpy parses longer ones slowly."""

MAX_INT_DIGITS = 4300
"""The most digits of an int (Python's own default limit, since int() takes quadratic time)."""

# Element kinds of numpy dtypes that travel as arrays: bool, signed and unsigned
# integers, floats, complex numbers, unicode strings and Python objects.
ARRAY_KINDS = "biufcUO"


class ProtocolError(ValueError):
    """A message that does not follow the encoding, or that the limits refuse (too large, too deep, too costly)."""


class Opaque:
    """A value that has no plain-data form: its type's name and a truncated repr.

    The grader can show it or compare its type, but never gets the object itself.
    """

    __slots__ = ("type", "repr")

    def __init__(self, type, repr):
        object.__setattr__(self, "type", type)
        object.__setattr__(self, "repr", repr)

    def __setattr__(self, name, value):
        raise AttributeError("Opaque values are immutable")

    def __eq__(self, other):
        return isinstance(other, Opaque) and (self.type, self.repr) == (other.type, other.repr)

    def __hash__(self):
        return hash((self.type, self.repr))

    def __repr__(self):
        return f"Opaque(type={self.type!r}, repr={self.repr!r})"


class Table:
    """A function given as the table of its values: `table(key)` returns a fresh copy
    of the value stored for `key` (a list comes back as a new list), and an unknown
    key raises KeyError naming it.

    It is how the grader hands an agent a plain-data function, such as the valid
    actions of each state (`actions(state)`), without sending code.
    """

    __slots__ = ("values",)

    def __init__(self, values):
        self.values = dict(values)

    def __call__(self, key):
        try:
            value = self.values[key]
        except KeyError:
            raise KeyError(f"no value is known for {key!r}") from None
        return list(value) if isinstance(value, list) else value

    def __eq__(self, other):
        return isinstance(other, Table) and self.values == other.values

    __hash__ = None

    def __repr__(self):
        return f"Table({self.values!r})"


# ---------------------------------------------------------------- encoding


def encode(value, depth=0):
    """`value` as a JSON-ready structure (see the module docstring for the rules)."""
    if depth > MAX_DEPTH:
        raise ProtocolError(f"the value is nested deeper than {MAX_DEPTH} levels (is it recursive?)")
    # The exact built-in types first: they make up nearly every message, and checking
    # them by identity spares the isinstance tests below (torch's is slow).
    kind = type(value)
    if kind is str or kind is bool or value is None:  # bool has no subclasses
        return value
    if kind is float:
        return _encode_float(value)
    if kind is int and value.bit_length() <= MAX_INT_BITS:
        return value
    if kind is list:
        return [encode(item, depth + 1) for item in value]
    if kind is dict:
        return _encode_dict(value, depth)
    if kind is tuple:
        return {"$tuple": [encode(item, depth + 1) for item in value]}
    numpy = sys.modules.get("numpy")
    torch = sys.modules.get("torch")
    # numpy first: numpy.float64 is a float and numpy.str_ a str, but both should keep their dtype.
    if numpy is not None and isinstance(value, (numpy.ndarray, numpy.generic)):
        return _encode_numpy(numpy, value, depth)
    if torch is not None and isinstance(value, torch.Tensor):
        return _encode_tensor(numpy, torch, value, depth)
    if isinstance(value, int):
        if value.bit_length() > MAX_INT_BITS:
            return _opaque(value)
        return int(value)
    if isinstance(value, float):
        return _encode_float(float(value))
    if isinstance(value, str):
        return str(value)
    if isinstance(value, complex):
        return {"$complex": [_encode_float(value.real), _encode_float(value.imag)]}
    if isinstance(value, (bytes, bytearray)):
        return {"$bytes": base64.b64encode(bytes(value)).decode("ascii")}
    if isinstance(value, list):
        return [encode(item, depth + 1) for item in value]
    if isinstance(value, tuple):
        return {"$tuple": [encode(item, depth + 1) for item in value]}
    if isinstance(value, dict):
        return _encode_dict(value, depth)
    if isinstance(value, frozenset):
        return {"$frozenset": [encode(item, depth + 1) for item in value]}
    if isinstance(value, set):
        return {"$set": [encode(item, depth + 1) for item in value]}
    if isinstance(value, Opaque):
        return {"$opaque": {"type": value.type, "repr": value.repr}}
    if isinstance(value, Table):
        return {"$table": [[encode(k, depth + 1), encode(v, depth + 1)] for k, v in value.values.items()]}
    return _opaque(value)


def _encode_float(number):
    """A finite float as itself; nan and the infinities as a tag (JSON has no literal for them)."""
    if math.isfinite(number):
        return number
    if math.isnan(number):
        return {"$float": "nan"}
    return {"$float": "inf" if number > 0 else "-inf"}


def _looks_like_tag(mapping):
    return len(mapping) == 1 and next(iter(mapping)).startswith("$")


def _encode_dict(mapping, depth):
    """A JSON object when every key is a string and it cannot be mistaken for a tag; else pairs."""
    items = list(mapping.items())
    if all(type(key) is str for key, _ in items) and not _looks_like_tag(mapping):
        return {key: encode(item, depth + 1) for key, item in items}
    return {"$map": [[encode(key, depth + 1), encode(item, depth + 1)] for key, item in items]}


def _encode_numpy(numpy, value, depth):
    """A numpy scalar or array with its dtype; element kinds outside ARRAY_KINDS are opaque."""
    if isinstance(value, numpy.ndarray):
        array = numpy.asarray(value)  # drops subclasses such as numpy.matrix or masked arrays
        if array.dtype.kind not in ARRAY_KINDS:
            return _opaque(value)
        if array.size > MAX_MESSAGE_BYTES // 2:  # each element needs at least two characters
            raise ProtocolError(f"an array of {array.size} elements is too large to send")
        data = _encode_elements(numpy, array, depth)
        return {"$ndarray": {"dtype": _dtype_name(numpy, array.dtype), "shape": list(array.shape), "data": data}}
    if value.dtype.kind not in ARRAY_KINDS or value.dtype.kind == "O":
        return _opaque(value)
    element = _encode_elements(numpy, numpy.asarray(value), depth)
    return {"$scalar": {"dtype": _dtype_name(numpy, value.dtype), "value": element}}


def _dtype_name(numpy, dtype):
    """The dtype's readable name ("float32") when it names it exactly, else its code ("<U5")."""
    try:
        return dtype.name if numpy.dtype(dtype.name) == dtype else dtype.str
    except TypeError:
        return dtype.str


def _encode_elements(numpy, array, depth):
    """The elements of `array` as nested lists, each element encoded by the rules above."""
    data = array.tolist()
    kind = array.dtype.kind
    if kind in "biu":
        return data  # tolist() already gives plain bools and ints
    if kind == "f" and bool(numpy.isfinite(array).all()):
        return data  # the common case: nothing needs a tag
    return _map_nested(data, array.ndim, lambda item: encode(item, depth + 1 + array.ndim))


def _map_nested(data, ndim, function):
    if ndim == 0:
        return function(data)
    return [_map_nested(item, ndim - 1, function) for item in data]


def _encode_tensor(numpy, torch, tensor, depth):
    """A torch tensor as the numpy array it holds (dtypes numpy lacks are widened first)."""
    try:
        tensor = tensor.detach().cpu()
        if tensor.layout != torch.strided:
            tensor = tensor.to_dense()
        tensor = tensor.resolve_conj().resolve_neg()
        try:
            array = tensor.numpy()
        except TypeError:  # bfloat16 and float8 have no numpy dtype: widen them
            array = tensor.float().numpy()
    except Exception:
        return _opaque(tensor)
    encoded = _encode_numpy(numpy, array, depth)
    return {"$tensor": encoded["$ndarray"]} if "$ndarray" in encoded else encoded


def _opaque(value):
    """What the grader may know of a value with no plain-data form: its type and a short repr."""
    kind = type(value)
    name = f"{getattr(kind, '__module__', '?')}.{getattr(kind, '__qualname__', kind.__name__)}"
    try:
        text = repr(value)
        if not isinstance(text, str):
            text = f"<{name} object>"
    except BaseException as error:  # the repr is someone else's code: it may raise anything
        text = f"<repr failed: {type(error).__name__}>"
    if len(text) > REPR_CHARS:
        text = text[:REPR_CHARS] + "..."
    return {"$opaque": {"type": name, "repr": text}}


def dumps(message):
    """`message` as one line of JSON bytes, newline included; raises ProtocolError when too large."""
    text = json.dumps(encode(message), allow_nan=False, ensure_ascii=True, separators=(",", ":"))
    line = text.encode("ascii") + b"\n"
    if len(line) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"a message of {len(line)} bytes is over the limit of {MAX_MESSAGE_BYTES} bytes")
    return line


# ---------------------------------------------------------------- decoding

_HASH_MODULUS = sys.hash_info.modulus  # ints below it are their own hash


class _Budget:
    """What the numpy arrays of one message may still allocate, in bytes."""

    __slots__ = ("left",)

    def __init__(self, message_bytes):
        self.left = ARRAY_BYTES_PER_BYTE * message_bytes + ARRAY_BYTES_FREE

    def spend(self, nbytes, what):
        """Take `nbytes` for `what`, or raise ProtocolError (before anything is allocated)."""
        if nbytes > self.left:
            raise ProtocolError(f"{what} would take {nbytes} bytes, more than the {self.left} bytes "
                                "left for the arrays of this message")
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
        if _looks_like_tag(data):
            (tag, payload), = data.items()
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
