"""The solution and hidden-test regions of a cell's source, found as nbgrader finds them.

nbgrader's preprocessors `ClearSolutions` and `ClearHiddenTests` take these regions out of
the student copy. Their delimiters are read from nbgrader itself, configured by this
course's `nbgrader_config.py` (the file every nbgrader command of the course is given),
never kept here. nbgrader's rule, used here too: a line that contains a region's begin
delimiter (`BEGIN SOLUTION`) starts the region and a later line that contains its end
delimiter (`END SOLUTION`) ends it; both delimiter lines belong to the region.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

from . import config


@dataclass(frozen=True)
class Region:
    """A kind of region: its name and the delimiters that begin and end it."""

    name: str
    begin: str
    end: str


@functools.cache
def regions() -> tuple[Region, Region]:
    """(the solution region, the hidden-test region), with the delimiters nbgrader uses in this course."""
    from nbgrader.preprocessors import ClearHiddenTests, ClearSolutions
    from traitlets.config.loader import PyFileConfigLoader

    loader = PyFileConfigLoader(config.NBGRADER_CONFIG.name, path=str(config.NBGRADER_CONFIG.parent))
    course = loader.load_config()
    solutions, hidden = ClearSolutions(config=course), ClearHiddenTests(config=course)
    return (
        Region("solution", solutions.begin_solution_delimeter, solutions.end_solution_delimeter),
        Region("hidden tests", hidden.begin_test_delimeter, hidden.end_test_delimeter),
    )


@dataclass(frozen=True)
class Split:
    """A source's lines (split at "\\n", as nbgrader splits them), in order: `inside` the regions, and
    `outside` them. The delimiter lines are in neither; a region never ended runs to the end of the source."""

    inside: list[str]
    outside: list[str]


def split(source: str) -> Split:
    """The lines of `source` inside and outside its solution and hidden-test regions."""
    inside, outside = [], []
    region = None  # the region the current line is in
    for line in source.split("\n"):
        if region is None:
            region = next((r for r in regions() if r.begin in line), None)
            if region is None:
                outside.append(line)
        elif region.end in line:
            region = None
        else:
            inside.append(line)
    return Split(inside, outside)
