"""An assignment's kit: its source notebook, hidden parts and reference program, loaded once per run."""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from . import config
from .errors import GraderError
from .hidden.common import Part
from .notebook import Assignment, Program, build_reference, load_assignment


@dataclass
class AssignmentKit:
    """Everything needed to grade one assignment, loaded once per run."""

    name: str
    assignment: Assignment
    parts: dict[str, Part]
    reference_program: Program
    preload: tuple[str, ...]  # what its workers import before any student code runs

    @classmethod
    def load(cls, name: str) -> "AssignmentKit":
        config.check_assignment(name)
        source = config.source_notebook(name)
        assignment = load_assignment(source)
        hidden = importlib.import_module(config.ASSIGNMENTS[name])
        parts = hidden.PARTS
        graded = [part.grade_id for part in assignment.parts]
        unknown = sorted(set(graded) ^ set(parts))
        if unknown:
            raise GraderError(
                f"{name}: the source notebook's graded cells {graded} and the hidden tests' parts "
                f"{sorted(parts)} disagree on {unknown}"
            )
        reference = build_reference(assignment, source, getattr(hidden, "REFERENCE_HELPERS", ()))
        return cls(name, assignment, parts, reference, config.WORKER_PRELOAD[name])
