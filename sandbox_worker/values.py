"""The plain-data values the grader and a worker exchange: the caps, ProtocolError, Opaque and Table.

These are the types and limits that `encoding` and `decoding` share; neither side ever
receives any other kind of object from the other.
"""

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


def looks_like_tag(mapping):
    """Whether a dict would be read as a tag: exactly one key, a string starting with "$"."""
    return len(mapping) == 1 and next(iter(mapping)).startswith("$")
