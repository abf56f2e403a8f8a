"""Encoding: any value as the JSON-ready plain data of one message (the rules in `wire`).

Values that JSON cannot say directly are *tagged*: a JSON object with exactly one key,
and that key starts with "$". What has no plain-data form travels as `Opaque` (its type
and a truncated repr); nothing is ever pickled. Only the standard library is imported;
numpy and torch are looked up in `sys.modules`, never imported here.
"""

import base64
import json
import math
import sys

from .values import (
    ARRAY_KINDS,
    MAX_DEPTH,
    MAX_INT_BITS,
    MAX_MESSAGE_BYTES,
    REPR_CHARS,
    Opaque,
    ProtocolError,
    Table,
    looks_like_tag,
)


def encode(value, depth=0):
    """`value` as a JSON-ready structure (the rules are in `wire`'s docstring)."""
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


def _encode_dict(mapping, depth):
    """A JSON object when every key is a string and it cannot be mistaken for a tag; else pairs."""
    items = list(mapping.items())
    if all(type(key) is str for key, _ in items) and not looks_like_tag(mapping):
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
