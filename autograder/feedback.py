"""Per-student feedback: a page that says, part by part, which behaviour differed.

It is built only from the verdicts (`StudentResult`), never from test code, so
nothing hidden can reach it. It goes where nbgrader puts feedback:
course/feedback/<student>/<assignment>/<assignment>.html.
"""

from __future__ import annotations

import html
from pathlib import Path

from .bounds import ID_CHARS, MESSAGE_CHARS, clean_text
from .results import StudentResult

STATUS_WORDS = {
    "passed": "passed",
    "failed": "a behaviour differed",
    "error": "your code raised an error",
    "timeout": "ran out of time",
    "memory": "ran out of memory",
    "missing": "missing from the submission",
}

STYLE = """
body { font-family: system-ui, sans-serif; max-width: 52rem; margin: 2rem auto; line-height: 1.45; }
table { border-collapse: collapse; width: 100%; }
th, td { border: 1px solid #ccc; padding: .4rem .6rem; vertical-align: top; text-align: left; }
td.passed { color: #1a7f37; } td.failed, td.error, td.timeout, td.memory, td.missing { color: #b3261e; }
pre { white-space: pre-wrap; background: #f6f8fa; padding: .6rem; }
.small { color: #555; font-size: .9em; }
"""


def feedback_path(course_dir: Path, assignment: str, student_id: str) -> Path:
    return course_dir / "feedback" / student_id / assignment / f"{assignment}.html"


def sandbox_summary(isolation: str) -> str:
    """What a student may read of the sandbox (`StudentResult.isolation`): its kind and its
    limits. Never a path of the grader's machine: the instructor's isolation line names
    what was bound in and hidden, which would tell a student where to aim."""
    if not isolation:
        return "not started"
    if isolation.startswith("private mount"):
        kind = "its own file system holding only Python and the course's libraries, no network, an unprivileged user"
    else:
        kind = "resource limits only"
    limits = [item for item in isolation.partition("limits: ")[2].split(", ") if item and "/" not in item]
    return f"{kind}; limits: {', '.join(limits)}" if limits else kind


def render(result: StudentResult, assignment: str) -> str:
    """The feedback page of one student, as HTML (every student-supplied text escaped).

    Its size is at most `bounds.feedback_bytes(len(result.parts))` in UTF-8: each text
    on it was cut to its cap (the verdicts' and notes' by `results`; the student id and
    the sandbox's description here), and there are at most bounds.NOTES notes besides
    the printed output and the note of how many were left out.
    """
    student = clean_text(result.student_id, ID_CHARS)
    isolation = clean_text(result.isolation or "not started", MESSAGE_CHARS)
    rows = "\n".join(
        f"<tr><td>{html.escape(part.grade_id)}</td><td class='{part.status}'>{STATUS_WORDS[part.status]}</td>"
        f"<td>{part.score:g} / {part.max_score:g}</td>"
        f"<td>{f'<pre>{html.escape(part.message)}</pre>' if part.message else ''}</td></tr>"
        for part in result.parts.values()
    )
    notes = "".join(f"<li><pre>{html.escape(note)}</pre></li>" for note in result.shown_notes)
    score = f"{result.score:g} / {result.max_score:g}"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Feedback: {html.escape(assignment)}</title>
<style>{STYLE}</style></head><body>
<h1>Feedback on {html.escape(assignment)}</h1>
<p>Student: <strong>{html.escape(student)}</strong>. Score: <strong>{score}</strong>.</p>
<table><tr><th>part</th><th>result</th><th>points</th><th>what differed</th></tr>
{rows}
</table>
{f"<h2>Notes on your submission</h2><ul>{notes}</ul>" if notes else ""}
<p class="small">Your code ran in an isolated sandbox ({html.escape(sandbox_summary(isolation))}).
Each part is judged by behaviour: any correct implementation gets full marks.</p>
</body></html>
"""


def write_feedback(result: StudentResult, assignment: str, course_dir: Path) -> Path:
    path = feedback_path(course_dir, assignment, result.student_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render(result, assignment), encoding="utf-8")
    return path
