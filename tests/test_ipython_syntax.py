"""autograder.ipython_syntax: which lines of a student's cell are IPython syntax, and
that finding them costs time linear in the cell's size, whatever the cell holds (the
grader does it before any sandbox, so a slow case would stop the grading of everyone)."""

from __future__ import annotations

import time
import tracemalloc

import pytest

from autograder.ipython_syntax import REMOVED_LINE, strip_ipython

PASS = REMOVED_LINE


def cpu_seconds(function, *args):
    """The process's CPU time `function(*args)` takes (other processes on the machine do not count)."""
    started = time.process_time()
    function(*args)
    return time.process_time() - started


def peak_bytes(function, *args):
    """The most memory Python allocated while `function(*args)` ran."""
    tracemalloc.start()
    try:
        function(*args)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


# --- what is IPython syntax -------------------------------------------------------------------


@pytest.mark.parametrize(
    "source, expected, removed",
    [
        ("%time x = 1\n!ls\n", f"{PASS}\n{PASS}\n", ["%time x = 1", "!ls"]),
        ("for i in range(3):\n    %time f(i)\n", f"for i in range(3):\n    {PASS}\n", ["%time f(i)"]),
        ("\t\f%who\n", f"\t\f{PASS}\n", ["%who"]),
        ("x = (1\n% 2)\n", "x = (1\n% 2)\n", []),
        ("x = [1,\n  # a comment ]\n!= 2]\n", "x = [1,\n  # a comment ]\n!= 2]\n", []),
        ("x = 1 + \\\n% 2\n", "x = 1 + \\\n% 2\n", []),
        ("\\\n%who\n", f"\\\n{PASS}\n", ["%who"]),  # a lone backslash joins nothing to the next line
        ("s = '''\n%d\n'''\n%who\n", f"s = '''\n%d\n'''\n{PASS}\n", ["%who"]),
        ('s = """ "" \\""" \n!x\n"""\n!y\n', f's = """ "" \\""" \n!x\n"""\n{PASS}\n', ["!y"]),
        ("s = 'a\\\n%d'\n%who\n", f"s = 'a\\\n%d'\n{PASS}\n", ["%who"]),  # backslash-newline inside a string
        ("s = r'\\''\n%who\n", f"s = r'\\''\n{PASS}\n", ["%who"]),
        ("d = {'(': '#'}\n%who\n", f"d = {{'(': '#'}}\n{PASS}\n", ["%who"]),
        ("x = 1  # (\n%who\n", f"x = 1  # (\n{PASS}\n", ["%who"]),
        ("x = 1\r\n%who\r\ny = 2\r\n", f"x = 1\r\n{PASS}\r\ny = 2\r\n", ["%who"]),
        ("x = f'{y}%'\n%who", f"x = f'{{y}}%'\n{PASS}", ["%who"]),
        ("x = 1 % 2\n", "x = 1 % 2\n", []),
    ],
)
def test_line_magics_are_found_where_a_statement_starts(source, expected, removed):
    """A % or ! line becomes `pass` at its indentation when a statement starts there; inside brackets,
    strings and backslash continuations it is left alone; comments and escapes are read as Python reads them."""
    assert strip_ipython(source) == (expected, removed)


def test_line_numbers_and_endings_are_kept():
    """Each removed line is replaced by exactly one line with the same line ending."""
    source = "a = 1\n%time b = 2\r\n!ls\rc = 3"
    stripped, _ = strip_ipython(source)
    assert stripped == f"a = 1\n{PASS}\r\n{PASS}\rc = 3"
    compile(stripped, "cell", "exec")


# --- the cost -------------------------------------------------------------------------------


def magic_lines_in_brackets(lines: int) -> str:
    """A cell of `lines` magic-looking lines inside one pair of brackets: none of them is a magic."""
    return "x = (\n" + "".join(f"%magic{i} line\n" for i in range(lines)) + ")\n"


def adversarial_cell(copies: int) -> str:
    """Every kind of line the scan must think about, `copies` times over."""
    block = (
        "x = (\n%a\n!b\n)\n%time y = 1\n"
        's = """\n%c\n""" + \'\\\'\' + "(" \n'
        "z = 1 + \\\n% 2\n"
        "\\\n!d\n"
        "w = '''" + "'\\'" * 20 + "'''  # ([{\n"
    )
    return block * copies


@pytest.mark.timeout(30)
def test_magic_looking_lines_in_brackets_take_linear_time():
    """2,000 magic-looking lines inside brackets (about 30 KB) are read in
    well under two seconds and little memory, and none is removed."""
    source = magic_lines_in_brackets(2_000)
    assert cpu_seconds(strip_ipython, source) < 2.0
    assert peak_bytes(strip_ipython, source) < 50 * len(source)
    assert strip_ipython(source) == (source, [])


@pytest.mark.timeout(60)
def test_the_cost_per_byte_does_not_grow_with_the_cell():
    """A cell 100 times larger costs at most about 100 times more (the cost per byte may vary by 3x)."""
    small, large = adversarial_cell(50), adversarial_cell(5_000)
    repeats = 100
    small_seconds = cpu_seconds(lambda: [strip_ipython(small) for _ in range(repeats)]) / repeats
    large_seconds = cpu_seconds(strip_ipython, large)
    per_byte_small, per_byte_large = small_seconds / len(small), large_seconds / len(large)
    assert per_byte_large < 3 * per_byte_small, (per_byte_small, per_byte_large)
    assert large_seconds < 5.0
