"""Run a hidden part inside the student's own kernel: plain nbgrader's way.

The source notebook's hidden test cells call `run_hidden_part`, so that
`nbgrader autograde` can grade the same parts the way nbgrader always does (the
benchmark compares the two). This is exactly the arrangement the trusted grader
exists to avoid: here the student's code shares the process with the tests.

The parts ask through `KernelSession`s, which perform the worker's own operations, so a
part says here what it says in the trusted grader: a student's exception comes out as
the same `StudentException`, with the same message.
"""

from __future__ import annotations

import importlib
import random

from . import config
from .notebook import build_reference, load_assignment
from .session import KernelSession

_references: dict[str, dict] = {}


def reference_namespace(assignment: str) -> dict:
    """The namespace of the reference solution: the source notebook's locked and
    solution cells (and the hidden tests' helpers for it), run in order in this process
    once (later calls share it)."""
    config.check_assignment(assignment)
    if assignment not in _references:
        source = config.source_notebook(assignment)
        helpers = getattr(importlib.import_module(config.ASSIGNMENTS[assignment]), "REFERENCE_HELPERS", ())
        program = build_reference(load_assignment(source), source, helpers)
        namespace: dict = {"__name__": f"reference_{assignment}"}
        for code, origin in zip(program.cells, program.origins):
            exec(compile(code, f"<{assignment}: {origin}>", "exec"), namespace)
        _references[assignment] = namespace
    return _references[assignment]


def run_hidden_part(assignment: str, grade_id: str, namespace: dict, seed: int = 0) -> None:
    """Run one hidden part against the objects in `namespace`; raise AssertionError
    with the part's message if a behaviour differs, and the WorkerError a worker's session
    would raise if the notebook raises or lacks what the part asks for."""
    config.check_assignment(assignment)
    part = importlib.import_module(config.ASSIGNMENTS[assignment]).PARTS[grade_id]
    rng = random.Random(f"{seed}:{grade_id}")
    student = KernelSession(namespace, origin="student")
    reference = KernelSession(reference_namespace(assignment), origin="reference")
    student.seed(rng.randrange(2**31))
    part.check(student, reference, rng)
