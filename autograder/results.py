"""The grader's verdicts, as plain data.

A `PartResult` is the verdict on one graded part (one nbgrader test cell, named by
its grade_id); a `StudentResult` gathers the parts of one submission. Their
`to_json` forms are exactly what `python -m autograder grade --json` writes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .bounds import MESSAGE_CHARS, NOTES, clean_text

STATUSES = ("passed", "failed", "error", "timeout", "memory", "missing")


@dataclass
class PartResult:
    """The verdict on one part.

    status: passed (full points), failed (a behaviour differed), error (the student's
        code raised, or returned something unusable), timeout (the part ran past its
        time limit), memory (the student's code ran out of memory), missing (the code
        the part needs is not in the submission).
    message: what the student sees: which behaviour differed, never test code; it is
        made safe and cut to bounds.MESSAGE_CHARS here (see bounds.clean_text).
    """

    grade_id: str
    score: float
    max_score: float
    status: str
    message: str = ""

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"unknown status {self.status!r}; expected one of {STATUSES}")
        if not 0 <= self.score <= self.max_score:
            raise ValueError(f"score {self.score} is outside [0, {self.max_score}] for part {self.grade_id}")
        self.message = clean_text(self.message, MESSAGE_CHARS)

    def to_json(self) -> dict:
        return {"score": self.score, "max_score": self.max_score, "status": self.status, "message": self.message}


@dataclass
class StudentResult:
    """Every part of one student's submission, plus what the grader noticed on the way.

    isolation: which sandbox was in force while this submission ran.
    notes: remarks about the submission as a whole (a duplicated cell, a locked cell
        that was edited and restored, output that was cut off), shown in the feedback;
        each distinct, made safe and cut, at most bounds.NOTES of them besides the printed
        output (see `add_note`).
    notes_left_out: how many more notes `add_note` was given past that.
    failure: why the submission could not be graded at all (an unreadable notebook),
        or "" when it was graded; exports report such a student as "grading failed".
    """

    student_id: str
    parts: dict[str, PartResult] = field(default_factory=dict)
    isolation: str = ""
    notes: list[str] = field(default_factory=list)
    failure: str = ""
    notes_left_out: int = 0

    def __post_init__(self):
        given, self.notes, self._noted = self.notes, [], set()
        for note in given:
            self.add_note(note)
        self.failure = clean_text(self.failure, MESSAGE_CHARS)

    def add_note(self, note: str, *, chars: int = MESSAGE_CHARS, always: bool = False) -> None:
        """Add `note`, made safe and cut to `chars` characters, unless the same note is
        there already. Past bounds.NOTES notes it is only counted (notes_left_out), unless
        `always` (the printed output, which is one note with a cap of its own). Time and
        memory are linear in min(len(note), chars), whatever number of notes came before."""
        note = clean_text(note, chars)
        if note in self._noted:
            return
        if len(self.notes) >= NOTES and not always:
            self.notes_left_out += 1
            return
        self._noted.add(note)
        self.notes.append(note)

    @property
    def shown_notes(self) -> list[str]:
        """The notes as the student reads them: every note kept, then one that says how
        many were left out, if any were."""
        if not self.notes_left_out:
            return list(self.notes)
        return [
            *self.notes,
            f"{self.notes_left_out} more notes on your submission were left out (at most {NOTES} are shown)",
        ]

    @property
    def score(self) -> float:
        return sum(part.score for part in self.parts.values())

    @property
    def max_score(self) -> float:
        return sum(part.max_score for part in self.parts.values())

    def to_json(self) -> dict:
        return {
            "score": self.score,
            "max_score": self.max_score,
            "parts": {grade_id: part.to_json() for grade_id, part in self.parts.items()},
        }


def ungraded(student_id: str, points: dict[str, float], reason: str) -> StudentResult:
    """The result of a submission that could not be graded at all: every part of
    `points` (grade_id -> its points) an error for `reason`, which is also the failure."""
    result = StudentResult(student_id, failure=reason)
    for grade_id, max_score in points.items():
        result.parts[grade_id] = PartResult(grade_id, 0.0, max_score, "error", reason)
    return result


def report_json(assignment: str, results: list[StudentResult]) -> dict:
    """The document `--json` writes: {"assignment": ..., "students": {id: ...}}."""
    return {"assignment": assignment, "students": {r.student_id: r.to_json() for r in results}}
