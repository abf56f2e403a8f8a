"""What must never reach a student, and a scan for it.

The secret text is read from its sources, never from a hand-kept list: every line of
the solution and hidden-test regions of every instructor notebook in solutions/ (as
nbgrader finds them, see `markers`), and every line of the hidden test modules in
autograder/hidden/. Only *distinctive* lines count: short or generic ones (`else:`,
`return total`, an import) could appear anywhere by chance.
"""

from __future__ import annotations

import html
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path

import nbformat

from . import config, markers

# A line must have at least this many characters, not counting spaces, to be distinctive.
MIN_DISTINCTIVE_CHARS = 24
MARKUP_SUFFIXES = {".html", ".htm"}
TEXT_SUFFIXES = {".html", ".htm", ".txt", ".md", ".ipynb", ".py", ".js", ".json", ".csv", ".yml", ".yaml", ".toml"}


@dataclass(frozen=True)
class Secret:
    """One distinctive line of secret text, and where it comes from."""

    line: str
    origin: str


@dataclass(frozen=True)
class Leak:
    """A secret line found in an artifact."""

    secret: Secret
    artifact: str

    def __str__(self) -> str:
        return f"{self.artifact} contains {self.secret.line!r} (from {self.secret.origin})"


def distinctive(line: str) -> str | None:
    """The line with its white space folded if it is distinctive, else None."""
    text = " ".join(line.split())
    if len(text.replace(" ", "")) < MIN_DISTINCTIVE_CHARS:
        return None
    header = text.endswith(":") and text.startswith(("def ", "class "))
    if header or text.startswith(("import ", "from ", "#", '"""', "'''")):
        return None
    return text


def split_notebook(path: Path) -> tuple[list[Secret], list[str]]:
    """The distinctive lines inside the solution and hidden-test regions of a notebook,
    and every line outside them (the given code, the public tests, the text)."""
    secrets, public = [], []
    notebook = nbformat.read(path, as_version=4)
    for number, cell in enumerate(notebook.cells, start=1):
        lines = markers.split(cell.source)
        origin = f"{path.parent.name} cell {number}"
        secrets += [Secret(text, origin) for text in map(distinctive, lines.inside) if text]
        public += lines.outside
    return secrets, public


def hidden_module_lines(path: Path) -> list[Secret]:
    """The distinctive code lines of a hidden test module. Docstrings, comments and
    lines that are only a string literal are left out: those strings are the messages
    feedback is meant to show."""
    secrets, in_docstring = [], False
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        stripped = line.strip()
        quotes = stripped.count('"""') + stripped.count("'''")
        if in_docstring or stripped.startswith(('"""', "'''")):
            in_docstring = (in_docstring or quotes == 1) and not (in_docstring and quotes)
            continue
        text = distinctive(line)
        if text and not re.match(r"""^[rbf]?["']""", text):
            secrets.append(Secret(text, f"{path.relative_to(config.REPO_ROOT)} line {number}"))
    return secrets


def secrets() -> list[Secret]:
    """Every secret line of the course: solution regions, hidden-test regions, hidden
    modules; less the lines that are public anyway because they also stand in rlcourse
    or outside the regions of an instructor notebook (a generic line such as
    `self.optimizer.zero_grad()` can be both given code and part of a solution)."""
    found, public = [], [p.read_text() for p in sorted((config.REPO_ROOT / "rlcourse").glob("*.py"))]
    for path in sorted(config.SOLUTIONS_DIR.glob("*/*.ipynb")):
        regions, outside = split_notebook(path)
        found += regions
        public += outside
    found += [s for path in sorted((config.AUTOGRADER_DIR / "hidden").glob("*.py")) for s in hidden_module_lines(path)]
    public_text = normalise("\n".join(public))
    return [secret for secret in found if secret.line not in public_text]


def normalise(text: str, *, markup: bool = False) -> str:
    """Text as a reader sees it: JSON escapes undone, white space folded, and with
    `markup` HTML tags and entities removed, so a line is found however a page or a
    notebook wraps it. (Only HTML loses its tags: in code, `a < b > c` is not a tag.)"""
    text = text.replace("\\n", "\n").replace('\\"', '"')
    if markup:
        text = html.unescape(re.sub(r"<[^>]+>", "", text))
    return " ".join(text.split())


def scan_text(text: str, artifact: str, known: list[Secret], *, markup: bool = False) -> list[Leak]:
    haystack = normalise(text, markup=markup)
    return [Leak(secret, artifact) for secret in known if secret.line in haystack]


def scan_path(path: Path, known: list[Secret] | None = None) -> list[Leak]:
    """Every secret line found in a file, a folder (recursively) or a zip archive."""
    known = secrets() if known is None else known
    leaks = []
    if path.is_dir():
        for file in sorted(p for p in path.rglob("*") if p.is_file()):
            leaks += scan_path(file, known)
    elif zipfile.is_zipfile(path) and path.suffix == ".zip":
        with zipfile.ZipFile(path) as archive:
            for name in archive.namelist():
                if Path(name).suffix in TEXT_SUFFIXES:
                    leaks += scan_text(
                        archive.read(name).decode("utf-8", "replace"),
                        f"{path.name}:{name}",
                        known,
                        markup=Path(name).suffix in MARKUP_SUFFIXES,
                    )
    elif path.suffix in TEXT_SUFFIXES:
        leaks += scan_text(
            path.read_text(encoding="utf-8", errors="replace"), str(path), known, markup=path.suffix in MARKUP_SUFFIXES
        )
    return leaks
