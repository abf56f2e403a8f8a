"""How much of what a student controls the grader takes in, keeps and shows.

Every cap on student-controlled data that the grader itself applies is stated here, in
one place, so that the grader's time and memory per submission, and the size of what it
writes about one, are bounded by these constants whatever the submission holds or its
worker sends. (What the worker itself may use, the sandbox's `Limits`, is separate.)

`clean_text` is the one way student-controlled text enters a verdict: cut to its cap
and made encodable, so that no later step (the feedback page, the report, the
gradebook, an export) can fail on it.
"""

from __future__ import annotations

import re

KiB, MiB = 1024, 1024**2

# --- the submitted notebook (notebook.py) --------------------------------------------

NOTEBOOK_BYTES = 64 * MiB
"""The largest notebook file read. A notebook saved after a run holds its outputs (plots,
logs), tens of MB of them; the worker gets the code only (`worker_copy`), and
NOTEBOOK_CONTAINERS bounds what parsing the rest costs."""

NOTEBOOK_CELLS = 2000
"""The most cells a notebook may have (the assignments have fewer than 30)."""

NOTEBOOK_CONTAINERS = 200_000
"""The most JSON objects and arrays a notebook may hold, counted as the `{` and `[` in its
file (in strings too, so a count over-estimates): each is a Python object, in memory
several times its size in the file, when the notebook is parsed. The assignments' hold
fewer than 300; outputs of printed arrays or JSON can hold many more."""

# --- text from a worker: errors, program reports, output (sandbox/, grader.py) ---------

NAME_CHARS = 100
"""An exception type's name."""

CODE_CHARS = 200
"""The source line an error points at."""

MESSAGE_CHARS = 2000
"""One error message, one part's verdict message, one note."""

NOTES = 50
"""The most notes on one submission; past it a single note says how many were left out."""

OUTPUT_CHARS = 70_000
"""The note of what the student's code printed: a little over the default
`Limits.output_bytes`, so that its marker of the bytes cut survives."""

# --- the feedback page (feedback.py) --------------------------------------------------

ID_CHARS = 200
"""The student id, as the page shows it."""

MARKUP_BYTES = 8 * KiB
"""The page's own markup and words (its style, headings and sentences)."""

ROW_BYTES = 256
"""The markup around one part's row or one note."""

ESCAPED_BYTES_PER_CHAR = 6
"""The most bytes one character becomes in the page: `"` is escaped as `&quot;`; no
character takes more than 4 bytes in UTF-8."""

CUT_MARKER_CHARS = 40
"""What `clean_text` adds to a text it cuts."""


def feedback_bytes(parts: int) -> int:
    """The most bytes a feedback page of an assignment with `parts` graded parts can
    take: its markup, plus the student id, the sandbox's description, every part's
    message, the notes (the one saying how many were left out too) and the printed
    output, each at its cap and escaped at the worst."""
    texts = parts + NOTES + 2  # the parts' messages, the notes, the left-out note, the description
    chars = texts * (MESSAGE_CHARS + CUT_MARKER_CHARS) + OUTPUT_CHARS + ID_CHARS + 2 * CUT_MARKER_CHARS
    texts += 1  # the printed output's row
    return MARKUP_BYTES + ROW_BYTES * texts + ESCAPED_BYTES_PER_CHAR * chars


# --- making text safe -----------------------------------------------------------------

# What UTF-8 cannot encode (a lone surrogate: Python strings can hold one, from JSON's
# "\ud800" or a file name's undecodable bytes) and what some readers stop at (NUL).
_UNSAFE = re.compile("[\x00\ud800-\udfff]")

REPLACEMENT = "\ufffd"


def clean_text(text: str, limit: int) -> str:
    """`text` cut to its first `limit` characters (then a marker of at most
    CUT_MARKER_CHARS saying how many more were cut), with every NUL and lone surrogate
    replaced by U+FFFD: the result encodes as UTF-8 and holds no NUL. Time and memory
    are linear in min(len(text), limit). Raises TypeError if `text` is not a str."""
    if not isinstance(text, str):
        raise TypeError(f"expected text, got {type(text).__name__}")
    cut = len(text) - limit
    if cut > 0:
        text = text[:limit]
    text = _UNSAFE.sub(REPLACEMENT, text)
    return text + f" [... {cut} more characters cut]" if cut > 0 else text


def text_or_none(value, limit: int) -> str | None:
    """`clean_text(value, limit)` for a str, None for anything else (a field of an
    untrusted reply that must be text if it is there at all)."""
    return clean_text(value, limit) if isinstance(value, str) else None
