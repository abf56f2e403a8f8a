"""What `grading.py` prints: each assignment's times, ratios and scores, and the paper estimate.

Pure bookkeeping over the seconds and scores `grading.py` measured; nothing here runs a
grader. Every measurement of one course comes as the four commands in a fixed order
(`COMMANDS`): plain nbgrader, this grader with 1 and with 2 workers, a local Dask cluster
of 2.
"""

from __future__ import annotations

import json
import os
import platform
import re
import statistics
from dataclasses import dataclass, field
from pathlib import Path

# The four commands of one course, in the order they run and are printed.
COMMANDS = ("plain nbgrader autograde", "this grader, 1 worker", "this grader, 2 workers", "local cluster of 2")
CLASS_SIZE = 1000  # students of the paper estimate
MACHINE_COUNTS = (1, 4, 16, 64)


@dataclass
class Student:
    student_id: str
    kind: str  # "correct", "wrong" or "stub"
    detail: str = ""  # for a wrong one: its bug


@dataclass
class Measurement:
    label: str
    seconds: list[float] = field(default_factory=list)
    scores: list[dict] = field(default_factory=list)  # per repeat: student -> part -> (score, max, note)

    @property
    def median(self) -> float:
        return statistics.median(self.seconds)


@dataclass
class Course:
    """One assignment's two courses: `small` (N/2 submissions) and `large` (N), each the four
    commands' measurements, and the students of each."""

    assignment: str
    small: list[Measurement]
    large: list[Measurement]
    fewer: list[Student]
    students: list[Student]

    def marginal(self) -> list[float] | None:
        """Each command's seconds per submission, start-up left out: (time on N less time on
        N/2) / (N - N/2); None when a larger course did not take longer (noise)."""
        extra = [big.median - little.median for little, big in zip(self.small, self.large)]
        if min(extra) <= 0:
            return None
        return [seconds / (len(self.students) - len(self.fewer)) for seconds in extra]

    def startup(self) -> float:
        """What `--workers 1` pays once, whatever the class: its time on N/2 less N/2
        marginal submissions (0 when the marginal cost is unknown or larger)."""
        marginal = self.marginal()
        if marginal is None:
            return 0.0
        return max(0.0, self.small[1].median - len(self.fewer) * marginal[1])


# --- the scores each command gave ----------------------------------------------------------------------


def nbgrader_scores(course: Path, db_url: str, assignment: str, students: list[Student]) -> dict:
    """Every part's auto score in plain nbgrader's gradebook, with what its test cell
    raised in the autograded notebook (if anything)."""
    from nbgrader.api import Gradebook, MissingEntry

    scores = {}
    with Gradebook(db_url) as gb:
        for student in students:
            try:
                submitted = gb.find_submission_notebook(assignment, assignment, student.student_id)
            except MissingEntry:
                scores[student.student_id] = None
                continue
            raised = cell_errors(course / "autograded" / student.student_id / assignment / f"{assignment}.ipynb")
            scores[student.student_id] = {
                grade.name: (grade.auto_score, grade.max_score, raised.get(grade.name)) for grade in submitted.grades
            }
    return scores


ANSI = re.compile(r"\x1b\[[0-9;]*m")


def cell_errors(notebook: Path) -> dict[str, str]:
    """grade_id -> what the test cell raised, and whether in its public tests or in the
    hidden part (whose frames run through run_hidden_part)."""
    import nbformat

    if not notebook.is_file():
        return {}
    errors = {}
    for cell in nbformat.read(notebook, as_version=4).cells:
        grade_id = cell.get("metadata", {}).get("nbgrader", {}).get("grade_id")
        for output in cell.get("outputs", []):
            if output.get("output_type") == "error":
                traceback = ANSI.sub("", "\n".join(output.get("traceback", [])))
                if "CellTimeoutError" in traceback:
                    # nbgrader's per-cell timeout, not a test: never the public tests' kind of difference.
                    errors[grade_id] = "the cell ran out of plain nbgrader's timeout (Execute.timeout)"
                    continue
                where = "hidden" if "run_hidden_part" in traceback else "public"
                errors[grade_id] = f"{where} test raised {output.get('ename')}: {output.get('evalue', '')}"
    return errors


def our_scores(report: Path) -> dict:
    """Every part's score in the grader's --json report."""
    document = json.loads(report.read_text())
    return {
        student: {
            part: (info["score"], info["max_score"], f"{info['status']}: {info['message']}")
            for part, info in result["parts"].items()
        }
        for student, result in document["students"].items()
    }


# --- one assignment -------------------------------------------------------------------


def print_times(course: Course, repeats: int) -> None:
    """The medians of the N course, and the throughput ratios of whole commands."""
    plain, one, two, cluster = course.large
    count = len(course.students)
    print()
    print(
        f"{course.assignment}: median of {repeats} run(s), {count} submissions, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}"
    )
    width = max(len(m.label) for m in course.large)
    print(f"{'':<{width}}  {'seconds':>8}  {'s/submission':>12}  {'submissions/s':>13}")
    for m in course.large:
        print(f"{m.label:<{width}}  {m.median:>8.1f}  {m.median / count:>12.2f}  {count / m.median:>13.3f}")
    print(f"throughput ratio, this grader (1 worker) / plain nbgrader:   {plain.median / one.median:.2f}")
    print(f"throughput ratio, this grader (2 workers) / (1 worker):      {one.median / two.median:.2f}")
    print(f"throughput ratio, this grader (2 workers) / plain nbgrader:  {plain.median / two.median:.2f}")
    print(f"time ratio, local cluster of 2 / 2 workers (Dask's cost):    {cluster.median / two.median:.2f}")


def print_marginal(course: Course) -> None:
    """What the N - N/2 extra submissions cost each command: start-up (imports, the workers'
    zygote, the reference's first worker, the local cluster) cancels out, so these ratios
    are the throughput of grading itself."""
    fewer, more = len(course.fewer), len(course.students)
    print(f"each command on {more} submissions less on {fewer}: the cost of {more - fewer} more, start-up left out")
    marginal = course.marginal()
    if marginal is None:
        print("a larger course did not take longer (too few submissions for the noise?): no ratios")
        return
    width = max(len(m.label) for m in course.small)
    print(f"{'':<{width}}  {'seconds':>8}  {'s/submission':>12}")
    for measurement, seconds in zip(course.small, marginal):
        print(f"{measurement.label:<{width}}  {seconds * (more - fewer):>8.1f}  {seconds:>12.2f}")
    plain, one, two, cluster = marginal
    print(f"per additional submission, this grader (1 worker) / plain nbgrader:   {plain / one:.2f}")
    print(f"per additional submission, this grader (2 workers) / (1 worker):      {one / two:.2f}")
    print(f"per additional submission, local cluster of 2 / 2 workers (time):     {cluster / two:.2f}")


def total(parts: dict | None) -> str:
    if parts is None:
        return "not graded"
    if any(score is None for score, _, _ in parts.values()):
        return "no score"
    return f"{sum(s for s, _, _ in parts.values()):g}/{sum(m for _, m, _ in parts.values()):g}"


def verdict_of(entry: tuple) -> object:
    """Score, maximum and status ("passed: ..." -> "passed"): what two runs of this grader
    must share exactly."""
    return entry[0], entry[1], (entry[2] or "").split(":")[0]


def differences(
    a: dict, b: dict, students: list[Student], key=lambda entry: entry[0]
) -> list[tuple[str, str, tuple, tuple]]:
    """(student, part, a's entry, b's entry) wherever two sets of scores differ in `key`."""
    found = []
    for student in students:
        sid = student.student_id
        mine, theirs = a.get(sid), b.get(sid)
        if mine is None or theirs is None:
            if (mine is None) != (theirs is None):
                x, y = ((None, None, "not graded" if entry is None else None) for entry in (mine, theirs))
                found.append((sid, "(all)", x, y))
            continue
        for part in dict.fromkeys([*theirs, *mine]):
            x, y = mine.get(part, (None, None, "no such part")), theirs.get(part, (None, None, "no such part"))
            if key(x) != key(y):
                found.append((sid, part, x, y))
    return found


def print_scores(measurements: list[Measurement], students: list[Student], table: bool = True) -> list[str]:
    """The scores side by side (from the first run, if `table`); print and return every
    difference that the design does not explain: between the graders, between 1 and 2
    workers or the cluster and 1 worker (score, maximum and status, exactly), or between the
    repeats of one command."""
    plain, one, two, cluster = measurements
    width = max(len("student"), *(len(s.student_id) for s in students))
    if table:
        print()
        print(
            f"{'student':<{width}}  {'nbgrader':>10}  {'ours (1w)':>10}  {'ours (2w)':>10}  {'cluster':>10}  submission"
        )
    for student in students if table else ():
        sid = student.student_id
        what = student.kind + (f": {student.detail}" if student.detail else "")
        row = "  ".join(f"{total(m.scores[0].get(sid)):>10}" for m in measurements)
        print(f"{sid:<{width}}  {row}  {what}")

    problems, explained = [], []
    for m in measurements:
        for repeat, scores in enumerate(m.scores[1:], start=2):
            for sid, part, x, y in differences(scores, m.scores[0], students):
                problems.append(f"{sid} {part}: {m.label} gave {x[0]} in run {repeat} but {y[0]} in run 1")
    for other in (two, cluster):
        for sid, part, x, y in differences(other.scores[0], one.scores[0], students, key=verdict_of):
            problems.append(
                f"{sid} {part}: {other.label} gave {x[0]}, {one.label} {y[0]} ({x[2] or ''} / {y[2] or ''})"
            )
    for sid, part, x, y in differences(plain.scores[0], one.scores[0], students):
        line = (
            f"{sid} {part}: plain nbgrader {x[0]:g} ({x[2] or 'passed'}); this grader {y[0]:g} ({y[2]})"
            if x[0] is not None and y[0] is not None
            else f"{sid} {part}: plain nbgrader {x}, this grader {y}"
        )
        # Plain nbgrader scores the whole test cell, public tests included; this grader
        # scores only the hidden part (the public tests are the student's own check).
        public = x[0] is not None and y[0] is not None and x[0] < y[0] and (x[2] or "").startswith("public")
        (explained if public else problems).append(line)

    # Plain nbgrader must give the solution full marks and the stub zero, or the comparison
    # means nothing (for example when its kernel cannot import the autograder package).
    for student in students:
        parts = plain.scores[0].get(student.student_id)
        if parts is None or student.kind == "wrong":
            continue
        got = sum(score or 0 for score, _, _ in parts.values())
        want = sum(max_score for _, max_score, _ in parts.values()) if student.kind == "correct" else 0
        if got != want:
            notes = " ".join(note or "" for _, _, note in parts.values())
            hint = (
                ""
                if not want
                else "; a cell ran out of plain nbgrader's timeout (a loaded machine?)"
                if "timeout" in notes
                else "; can its kernel import the autograder package? (see its log, --keep)"
            )
            problems.append(
                f"{student.student_id}: plain nbgrader gave {total(parts)} to a {student.kind} "
                f"submission, expected {want:g}{hint}"
            )
    if explained:
        print(
            "differences explained by the public tests (plain nbgrader scores the whole test cell, public "
            "asserts included; this grader scores the hidden part only):"
        )
        for line in explained:
            print(f"  {shorten(line)}")
    if problems:
        print("the graders DISAGREE:")
        for line in problems:
            print(f"  {shorten(line)}")
    else:
        print(
            ("otherwise the scores agree" if explained else "the scores agree")
            + ": plain nbgrader and this grader (1 and 2 workers, the local cluster, every run) gave every part "
            "the same score"
        )
    return problems


def shorten(text: str, limit: int = 400) -> str:
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def print_overview(courses: list[Course]) -> None:
    """One line per assignment: its whole-command ratios on N submissions, and the same
    per additional submission (start-up left out), as the tables above give them."""
    print()
    print("every assignment: ratios of whole commands on N submissions | per additional submission")
    print(
        f"{'assignment':<27} {'N':>3}  {'1w/nbg':>6} {'2w/1w':>6} {'dask/2w':>7} |"
        f" {'s/sub 1w':>8} {'1w/nbg':>6} {'2w/1w':>6} {'dask/2w':>7}"
    )
    for course in courses:
        plain, one, two, cluster = (m.median for m in course.large)
        ratios = f"{plain / one:>6.2f} {one / two:>6.2f} {cluster / two:>7.2f}"
        row = f"{course.assignment:<27} {len(course.students):>3}  {ratios} |"
        marginal = course.marginal()
        if marginal is None:
            print(f"{row} (a larger course did not take longer)")
            continue
        m_plain, m_one, m_two, m_cluster = marginal
        print(f"{row} {m_one:>8.2f} {m_plain / m_one:>6.2f} {m_one / m_two:>6.2f} {m_cluster / m_two:>7.2f}")
    print("(1w/nbg and 2w/1w: throughput ratios; dask/2w: time ratio, above 1 what Dask's scheduling costs)")


# --- the paper estimate ---------------------------------------------------------------


def class_hours(
    per_submission: dict[str, float],
    startup: dict[str, float],
    *,
    students: int,
    machines: int,
    cores: int,
    speedup_two: float,
    dask_ratio: float,
) -> float:
    """Hours to grade `students` submissions of every assignment in `per_submission` on
    `machines` machines of `cores` cores, each running one grading process per core:

        hours = sum over assignments a of
                  ( students * per_submission[a] * scheduling / (machines * cores * efficiency)
                    + startup[a] ) / 3600

    where per_submission[a] is one grading process's marginal seconds per submission,
    efficiency = speedup_two / 2 (what each of two processes side by side keeps of one
    alone's throughput, taken to hold for every core of a machine), scheduling = dask_ratio
    when the machines are a Dask cluster (machines > 1) and 1 on one machine (--workers), and
    startup[a] is paid once per assignment (each machine starts at once, side by side). The
    class is taken to spread evenly over the processes (no rounding up)."""
    efficiency = speedup_two / 2
    scheduling = dask_ratio if machines > 1 else 1.0
    processes = machines * cores
    seconds = sum(
        students * cost * scheduling / (processes * efficiency) + startup[assignment]
        for assignment, cost in per_submission.items()
    )
    return seconds / 3600


def print_estimate(courses: list[Course], assignments_in_course: int) -> None:
    """The paper estimate for a class of CLASS_SIZE students on each of MACHINE_COUNTS
    machines of this machine's cores, from the courses' marginal costs. An assignment whose
    larger course was not slower (noise) counts with its whole commands' seconds per
    submission instead, start-up included (an upper bound), and the estimate says so."""
    if not courses:
        return
    costs = {course.assignment: course.marginal() for course in courses}
    whole = [course.assignment for course in courses if costs[course.assignment] is None]
    for course in courses:
        if costs[course.assignment] is None:
            costs[course.assignment] = [m.median / len(course.students) for m in course.large]
    # The mix of every assignment measured: its 1-worker, 2-worker and cluster seconds summed.
    one, two, cluster = (sum(cost[i] for cost in costs.values()) for i in (1, 2, 3))
    speedup_two, dask_ratio = one / two, cluster / two
    per_submission = {assignment: cost[1] for assignment, cost in costs.items()}
    startup = {course.assignment: course.startup() for course in courses}
    cores = os.cpu_count() or 1
    print()
    print(
        f"paper estimate: {CLASS_SIZE:,} students x {len(courses)} assignment(s) ({', '.join(costs)}) on machines "
        f"of {cores} cores, one grading process per core"
    )
    for machines in MACHINE_COUNTS:
        hours = class_hours(
            per_submission,
            startup,
            students=CLASS_SIZE,
            machines=machines,
            cores=cores,
            speedup_two=speedup_two,
            dask_ratio=dask_ratio,
        )
        print(f"  {machines:>3} machine{'s' if machines > 1 else ' '}  {hours:>8.2f} h")
    print(
        "  assumes: every submission costs what the measured mix (correct, wrong, stub) cost --workers 1 per further "
        + "submission ("
        + ", ".join(f"{a} {s:.1f} s" for a, s in per_submission.items())
        + f"); {cores} processes per machine keep the 2-worker speed-up ({speedup_two:.2f} of 2); Dask's scheduling "
        f"costs the measured cluster/2-worker time ratio ({dask_ratio:.2f}) on more than one machine; start-up once "
        f"per machine per assignment ({sum(startup.values()):.0f} s in all), the machines side by side"
        + (f"; whole commands' seconds per submission, start-up included, for {', '.join(whole)}" if whole else "")
        + (
            f"; {len(courses)} of the course's {assignments_in_course} assignments"
            if len(courses) < assignments_in_course
            else ""
        )
    )
