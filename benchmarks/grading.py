"""Throughput of the trusted grader against plain `nbgrader autograde`, measured in one run.

    python benchmarks/grading.py [--submissions N] [--repeats R] [--keep]

Run it with the project's virtualenv Python (nbgrader, and the `alembic` command that
nbgrader runs, are looked for next to that Python first, then on PATH). As root the
grader's workers run in their namespaces, as they do when grading for real.

In a temporary folder it builds an nbgrader course for ps1_mdp_review (its own
nbgrader_config.py and gradebook, the instructor's source notebook in source/), runs
`nbgrader generate_assignment` there, and writes N submissions into
submitted/<student>/ps1_mdp_review/: in turn a correct one (the solution notebook), a
wrong one (the solution with one classic bug from tests/ps1_submissions.py, a different
bug each time) and a stub (the release copy just generated). Then, in this one run, it
times grading all of them

  (a) by plain `nbgrader autograde ps1_mdp_review --force` (hidden tests in the student's
      kernel, through autograder.in_kernel);
  (b) by `python -m autograder grade` with --workers 1, into a course folder of its own;
  (c) the same with --workers 2 (two grading processes, each on a CPU of its own);

each R times in turn (a, b, c, a, b, c, ...), and prints the median seconds,
submissions per second and the throughput ratios. The machines are noisy, so only
ratios measured side by side mean anything. It also prints the score each grader gave
each submission and says where they disagree (exit status 1 if they do).

Each time is the whole command, process start-up included. So that start-up does not
hide the throughput of grading itself, it first does the same on a course of N/2
submissions, and prints what the N/2 more cost each command (the time on N less the
time on N/2) and those ratios. Nothing is written into the repository; the temporary folder is
removed at the end unless --keep is given.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
ASSIGNMENT = "ps1_mdp_review"
KINDS = ("correct", "wrong", "stub")  # the mix, in turn
WORKER_COUNTS = (1, 2)
LOG_TAIL_LINES = 30

# The project's packages and the test suite's submission builders, from this checkout,
# imported without writing bytecode caches into it.
sys.path[:0] = [str(REPO_ROOT), str(REPO_ROOT / "tests")]
sys.dont_write_bytecode = True

from autograder.__main__ import positive_int  # noqa: E402  (the grader's own option check)


class BenchmarkError(Exception):
    """Something the benchmark cannot go on without; the message says what to fix."""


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


# --- the tools ------------------------------------------------------------------------


def find_tool(name: str) -> Path:
    """`name` next to this Python (a virtualenv's bin/), else on PATH."""
    beside = Path(sys.executable).parent / name
    if beside.is_file() and os.access(beside, os.X_OK):
        return beside
    found = shutil.which(name)
    if found is None:
        raise BenchmarkError(
            f"`{name}` was found neither next to {sys.executable} nor on PATH; run this script with the "
            "Python of the virtualenv that has the project installed (`make venv` creates .venv), e.g. "
            ".venv/bin/python benchmarks/grading.py"
        )
    return Path(found)


def tool_environment(tools: list[Path]) -> dict[str, str]:
    """The environment of every command: the tools' folders first on PATH (nbgrader runs
    `alembic`), and this checkout importable (the hidden test cells import autograder)."""
    env = dict(os.environ)
    folders = list(dict.fromkeys(str(tool.parent) for tool in tools))
    env["PATH"] = os.pathsep.join(folders + [env.get("PATH", "")])
    env["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def run(command: list, *, cwd: Path, env: dict, log: Path, what: str) -> float:
    """Run `command`, its output into `log`; return its wall-clock seconds. A failure
    raises BenchmarkError with the end of the log."""
    start = time.perf_counter()
    with log.open("w") as out:
        try:
            completed = subprocess.run(
                [str(c) for c in command],
                cwd=cwd,
                env=env,
                stdout=out,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
            )
        except OSError as error:
            raise BenchmarkError(f"{what} could not be started: {error}") from None
    seconds = time.perf_counter() - start
    if completed.returncode != 0:
        tail = "\n".join(log.read_text(errors="replace").splitlines()[-LOG_TAIL_LINES:])
        raise BenchmarkError(
            f"{what} failed with exit status {completed.returncode}; the end of its output ({log}):\n{tail}"
        )
    return seconds


# --- the course -----------------------------------------------------------------------

NBGRADER_CONFIG = """\
# The benchmark's own nbgrader course: everything lives in this folder.
c = get_config()
c.CourseDirectory.root = {root!r}
c.CourseDirectory.db_url = {db_url!r}
"""


def make_course(root: Path, nbgrader: Path, env: dict, source: Path) -> tuple[str, str]:
    """An nbgrader course in `root` with the assignment generated; returns its config
    option and its gradebook URL."""
    db_url = f"sqlite:///{root / 'gradebook.db'}"
    (root / "nbgrader_config.py").write_text(NBGRADER_CONFIG.format(root=str(root), db_url=db_url))
    (root / "source" / ASSIGNMENT).mkdir(parents=True)
    shutil.copyfile(source, root / "source" / ASSIGNMENT / f"{ASSIGNMENT}.ipynb")
    # nbgrader adds ".py" when it checks that the config file exists (see autograder/nbgrader_config.py).
    config_option = f"--JupyterApp.config_file={root / 'nbgrader_config'}"
    run(
        [nbgrader, "generate_assignment", ASSIGNMENT, config_option],
        cwd=root,
        env=env,
        log=root / "generate_assignment.log",
        what="nbgrader generate_assignment",
    )
    release = root / "release" / ASSIGNMENT / f"{ASSIGNMENT}.ipynb"
    if not release.is_file():
        raise BenchmarkError(f"nbgrader generate_assignment did not write {release}")
    return config_option, db_url


def make_submissions(root: Path, count: int, release: Path) -> list[Student]:
    """`count` submissions in root/submitted/, correct, wrong and stub in turn."""
    import nbformat
    from notebook_edits import base_notebook
    from ps1_submissions import MUTANTS

    # The first bug of each part, then the others, so that a few wrong ones break different parts.
    firsts, parts = [], set()
    for mutant in MUTANTS:
        if mutant.loses[0] not in parts:
            firsts.append(mutant)
            parts.add(mutant.loses[0])
    mutants = firsts + [mutant for mutant in MUTANTS if mutant not in firsts]
    students = []
    for index in range(count):
        kind = KINDS[index % len(KINDS)]
        student = Student(f"s{index + 1:02d}_{kind}", kind)
        target = root / "submitted" / student.student_id / ASSIGNMENT / f"{ASSIGNMENT}.ipynb"
        target.parent.mkdir(parents=True)
        if kind == "stub":
            shutil.copyfile(release, target)
        else:
            notebook = base_notebook(ASSIGNMENT, "solution")
            if kind == "wrong":
                mutant = mutants[(index // len(KINDS)) % len(mutants)]
                student.detail = mutant.name
                for edit in mutant.edits:
                    edit.apply(notebook)
            nbformat.write(notebook, target)
        students.append(student)
    return students


# --- the two graders ------------------------------------------------------------------


def nbgrader_scores(course: Path, db_url: str, students: list[Student]) -> dict:
    """Every part's auto score in plain nbgrader's gradebook, with what its test cell
    raised in the autograded notebook (if anything)."""
    from nbgrader.api import Gradebook, MissingEntry

    scores = {}
    with Gradebook(db_url) as gb:
        for student in students:
            try:
                submitted = gb.find_submission_notebook(ASSIGNMENT, ASSIGNMENT, student.student_id)
            except MissingEntry:
                scores[student.student_id] = None
                continue
            raised = cell_errors(course / "autograded" / student.student_id / ASSIGNMENT / f"{ASSIGNMENT}.ipynb")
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
                where = (
                    "hidden" if "run_hidden_part" in ANSI.sub("", "\n".join(output.get("traceback", []))) else "public"
                )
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


def measure(args, tmp: Path, count: int, students: list[Student]) -> list[Measurement]:
    """Time the three commands on a course of `count` submissions (in tmp/size-<count>)."""
    nbgrader, alembic = find_tool("nbgrader"), find_tool("alembic")
    env = tool_environment([nbgrader, alembic])
    tmp = tmp / f"size-{count}"
    course = tmp / "nbgrader"
    from autograder import config

    course.mkdir(parents=True)
    print(f"building an nbgrader course with {count} submissions ...", flush=True)
    config_option, db_url = make_course(course, nbgrader, env, config.source_notebook(ASSIGNMENT))
    students[:] = make_submissions(course, count, course / "release" / ASSIGNMENT / f"{ASSIGNMENT}.ipynb")
    counts = ", ".join(f"{sum(s.kind == k for s in students)} {k}" for k in KINDS)
    print(f"grading {len(students)} submissions of {ASSIGNMENT} ({counts}), {args.repeats} time(s) each", flush=True)

    plain = Measurement("plain nbgrader autograde")
    ours = {
        workers: Measurement(f"this grader, {workers} worker{'s' if workers > 1 else ''}") for workers in WORKER_COUNTS
    }
    for repeat in range(args.repeats):
        tag = f"[{repeat + 1}/{args.repeats}]"
        print(f"{tag} {plain.label} ...", end=" ", flush=True)
        seconds = run(
            [nbgrader, "autograde", ASSIGNMENT, "--force", config_option],
            cwd=course,
            env=env,
            log=tmp / f"nbgrader-{repeat + 1}.log",
            what="nbgrader autograde",
        )
        plain.seconds.append(seconds)
        plain.scores.append(nbgrader_scores(course, db_url, students))
        print(f"{seconds:.1f} s", flush=True)
        for workers, measurement in ours.items():
            print(f"{tag} {measurement.label} ...", end=" ", flush=True)
            name = f"ours-{workers}w-{repeat + 1}"
            report = tmp / f"{name}.json"
            log = tmp / f"{name}.log"
            seconds = run(
                [
                    sys.executable,
                    "-m",
                    "autograder",
                    "grade",
                    ASSIGNMENT,
                    course / "submitted",
                    "--course",
                    tmp / name,
                    "--workers",
                    workers,
                    "--json",
                    report,
                ],
                cwd=tmp,
                env=env,
                log=log,
                what=f"python -m autograder grade --workers {workers}",
            )
            measurement.seconds.append(seconds)
            measurement.scores.append(our_scores(report))
            print(f"{seconds:.1f} s", flush=True)
            if "WITHOUT namespaces" in log.read_text(errors="replace"):
                print("    note: the grader's workers ran without namespaces (not root?); see", log)
    return [plain, *ours.values()]


# --- the report -----------------------------------------------------------------------


def print_times(measurements: list[Measurement], count: int, repeats: int) -> None:
    plain, one, two = measurements
    print()
    print(
        f"median of {repeats} run(s), {count} submissions, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    width = max(len(m.label) for m in measurements)
    print(f"{'':<{width}}  {'seconds':>8}  {'submissions/s':>13}")
    for m in measurements:
        print(f"{m.label:<{width}}  {m.median:>8.1f}  {count / m.median:>13.3f}")
    print()
    print(f"throughput ratio, this grader (1 worker) / plain nbgrader:   {plain.median / one.median:.2f}")
    print(f"throughput ratio, this grader (2 workers) / (1 worker):      {one.median / two.median:.2f}")
    print(f"throughput ratio, this grader (2 workers) / plain nbgrader:  {plain.median / two.median:.2f}")


def print_marginal(small: list[Measurement], large: list[Measurement], fewer: int, more: int) -> None:
    """What the `more - fewer` extra submissions of the large course cost each command:
    its time less the small course's. Start-up (imports, the workers' zygote, the reference's
    first worker) cancels out, so these ratios are the throughput of grading itself."""
    count = more - fewer
    extra = [big.median - little.median for little, big in zip(small, large)]
    print()
    print(f"each command on {more} submissions less on {fewer}: the cost of {count} more, start-up left out")
    width = max(len(m.label) for m in small)
    print(f"{'':<{width}}  {'seconds':>8}  {'s/submission':>12}")
    for measurement, seconds in zip(small, extra):
        print(f"{measurement.label:<{width}}  {seconds:>8.1f}  {seconds / count:>12.2f}")
    plain, one, two = extra
    if min(extra) <= 0:
        print("a larger course did not take longer (too few submissions for the noise?): no ratios")
        return
    print()
    print(f"per additional submission, this grader (1 worker) / plain nbgrader:   {plain / one:.2f}")
    print(f"per additional submission, this grader (2 workers) / (1 worker):      {one / two:.2f}")


def total(parts: dict | None) -> str:
    if parts is None:
        return "not graded"
    if any(score is None for score, _, _ in parts.values()):
        return "no score"
    return f"{sum(s for s, _, _ in parts.values()):g}/{sum(m for _, m, _ in parts.values()):g}"


def differences(a: dict, b: dict, students: list[Student]) -> list[tuple[str, str, tuple, tuple]]:
    """(student, part, a's entry, b's entry) wherever two sets of scores differ."""
    found = []
    for student in students:
        sid = student.student_id
        mine, theirs = a.get(sid), b.get(sid)
        if mine is None or theirs is None:
            if (mine is None) != (theirs is None):
                found.append(
                    (
                        sid,
                        "(all)",
                        (None, None, "not graded" if mine is None else None),
                        (None, None, "not graded" if theirs is None else None),
                    )
                )
            continue
        for part in dict.fromkeys([*theirs, *mine]):
            x, y = mine.get(part, (None, None, "no such part")), theirs.get(part, (None, None, "no such part"))
            if x[0] != y[0]:
                found.append((sid, part, x, y))
    return found


def print_scores(measurements: list[Measurement], students: list[Student], table: bool = True) -> list[str]:
    """The scores side by side (from the first run, if `table`); print and return every
    difference that the design does not explain: between the graders, between 1 and 2
    workers, or between the repeats of one grader."""
    plain, one, two = measurements
    print()
    width = max(len("student"), *(len(s.student_id) for s in students))
    if table:
        print(f"{'student':<{width}}  {'nbgrader':>10}  {'ours (1w)':>10}  {'ours (2w)':>10}  submission")
    for student in students if table else ():
        sid = student.student_id
        what = student.kind + (f": {student.detail}" if student.detail else "")
        print(
            f"{sid:<{width}}  {total(plain.scores[0].get(sid)):>10}  {total(one.scores[0].get(sid)):>10}  "
            f"{total(two.scores[0].get(sid)):>10}  {what}"
        )

    problems, explained = [], []
    for m in measurements:
        for repeat, scores in enumerate(m.scores[1:], start=2):
            for sid, part, x, y in differences(scores, m.scores[0], students):
                problems.append(f"{sid} {part}: {m.label} gave {x[0]} in run {repeat} but {y[0]} in run 1")
    for sid, part, x, y in differences(two.scores[0], one.scores[0], students):
        problems.append(f"{sid} {part}: {two.label} gave {x[0]}, {one.label} {y[0]} ({x[2] or ''} / {y[2] or ''})")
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
            hint = "; can its kernel import the autograder package? (see its log, --keep)" if want else ""
            problems.append(
                f"{student.student_id}: plain nbgrader gave {total(parts)} to a {student.kind} "
                f"submission, expected {want:g}{hint}"
            )
    print()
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
            "otherwise the scores agree: plain nbgrader and this grader (1 and 2 workers, every run) gave "
            "every part the same score"
            if explained
            else "the scores agree: plain nbgrader and this grader (1 and 2 workers, every run) gave every part "
            "the same score"
        )
    return problems


def shorten(text: str, limit: int = 400) -> str:
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


# --- main -----------------------------------------------------------------------------


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    # A small class: with fewer, the start-up that every command pays once (Python and its
    # imports, the workers' zygote, the reference's first worker) is a large part of the
    # shorter runs.
    parser.add_argument(
        "--submissions",
        type=positive_int,
        default=48,
        help="how many submissions, correct, wrong and stub in turn (default 48); "
        "a course of half as many is graded too",
    )
    # One pair of runs is not enough here: these machines' speed swings by a quarter
    # within a minute, and one unlucky run moves a ratio by as much.
    parser.add_argument(
        "--repeats",
        type=positive_int,
        default=3,
        help="time each grader this many times, in turn, and take the median (default 3)",
    )
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder (logs, courses) and say where")
    args = parser.parse_args(argv)
    if args.submissions < 2:
        parser.error("--submissions: at least 2 (a course of half as many is graded too)")

    try:
        import nbformat  # noqa: F401
        import nbgrader  # noqa: F401

        from autograder import config  # noqa: F401
    except ImportError as error:
        print(
            f"error: {error}; run this script with the Python of the virtualenv that has the project "
            "installed (`make venv` creates .venv)",
            file=sys.stderr,
        )
        return 2

    tmp = Path(tempfile.mkdtemp(prefix="grading-benchmark-"))
    students: list[Student] = []
    fewer: list[Student] = []
    try:
        smaller = measure(args, tmp, args.submissions // 2, fewer)
        measurements = measure(args, tmp, args.submissions, students)
        print_times(measurements, len(students), args.repeats)
        print_marginal(smaller, measurements, len(fewer), len(students))
        problems = print_scores(measurements, students)
        print(f"and on the course of {len(fewer)} submissions:", end="")
        problems += print_scores(smaller, fewer, table=False)
    except BenchmarkError as error:
        print(f"\nerror: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\ninterrupted", file=sys.stderr)
        return 130
    finally:
        if args.keep:
            print(f"\nthe courses, reports and logs are in {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
