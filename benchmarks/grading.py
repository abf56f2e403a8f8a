"""Throughput of the trusted grader against plain `nbgrader autograde`, every assignment, in one run.

    python benchmarks/grading.py [--assignments A [A ...]] [--submissions N] [--repeats R] [--quick] [--keep]

Run it with the project's virtualenv Python (nbgrader, and the `alembic` command that
nbgrader runs, are looked for next to that Python first, then on PATH). As root the
grader's workers run in their namespaces, as they do when grading for real.

For each assignment (default: every one in autograder.config.ASSIGNMENTS) it builds, in a
temporary folder, an nbgrader course of its own (config, gradebook, `nbgrader
generate_assignment`) with N submissions in submitted/: in turn a correct one (the
solution), a wrong one (the solution with a classic bug from the MUTANTS of
tests/psN_submissions.py, a different bug each time) and a stub (the release copy). It
times (a) plain `nbgrader autograde --force` (hidden tests in the student's kernel,
through autograder.in_kernel), (b) `python -m autograder grade --workers 1`, (c) the same
with --workers 2 and (d) with --cluster local:2, each R times in turn, and on a course of
N/2 too, so that the difference (the marginal cost) leaves start-up out. Per assignment it
prints the medians, seconds per submission, the ratios (1 worker / plain nbgrader and
2 / 1 workers in throughput, local cluster / 2 workers in time: what Dask's scheduling
costs on one machine) and every score, with the disagreements (exit status 1; the cluster
must agree with 1 worker exactly); at the end, a paper estimate of 1,000 students times
the assignments on 1 to 64 machines (grading_report.class_hours; benchmarks/README.md).

N defaults to 4 (2 correct, 1 wrong, 1 stub; and a course of 2) and R to 1: on 2 cores,
beside another grading job, one such run of every assignment took 38 minutes (ps1 5, ps2
8, ps3 11, ps4 7, ps5 7), already past the half hour this script may take, and 4 is the
smallest course that holds a stub beside the correct and wrong ones. --quick
(--submissions 2 --repeats 1) is a smoke test. Nothing is written into the repository;
the temporary folder is removed unless --keep.
"""

from __future__ import annotations

import argparse
import importlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
ASSIGNMENT = "ps1_mdp_review"  # the class of benchmarks/checkouts.py
KINDS = ("correct", "wrong", "stub")  # the mix, in turn
LOG_TAIL_LINES = 30
DEFAULT_SUBMISSIONS = 4  # of each assignment; the docstring says why so few
DEFAULT_REPEATS = 1
QUICK = {"submissions": 2, "repeats": 1}

# The project's packages and the test suite's submission builders, from this checkout,
# imported without writing bytecode caches into it.
sys.path[:0] = [str(REPO_ROOT), str(REPO_ROOT / "tests")]
sys.dont_write_bytecode = True

from grading_report import (  # noqa: E402
    COMMANDS,
    Course,
    Measurement,
    Student,
    nbgrader_scores,
    our_scores,
    print_estimate,
    print_marginal,
    print_overview,
    print_scores,
    print_times,
)

from autograder.__main__ import positive_int  # noqa: E402  (the grader's own option check)


class BenchmarkError(Exception):
    """Something the benchmark cannot go on without; the message says what to fix."""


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
# nbgrader's default, 30 s a cell, is less than a learning part's cell takes on a loaded
# machine (ps3's did); the benchmark times the work, not a cut-off.
c.Execute.timeout = {timeout}
"""
NBGRADER_CELL_SECONDS = 600


def notebook_in(root: Path, folder: str, assignment: str) -> Path:
    """root/<folder>/<assignment>/<assignment>.ipynb, nbgrader's place for a notebook."""
    return root / folder / assignment / f"{assignment}.ipynb"


def make_course(root: Path, nbgrader: Path, env: dict, assignment: str) -> tuple[str, str]:
    """An nbgrader course in `root` with `assignment` generated; returns its config option
    and its gradebook URL."""
    from autograder import config

    db_url = f"sqlite:///{root / 'gradebook.db'}"
    (root / "nbgrader_config.py").write_text(
        NBGRADER_CONFIG.format(root=str(root), db_url=db_url, timeout=NBGRADER_CELL_SECONDS)
    )
    notebook_in(root, "source", assignment).parent.mkdir(parents=True)
    shutil.copyfile(config.source_notebook(assignment), notebook_in(root, "source", assignment))
    # nbgrader adds ".py" when it checks that the config file exists (see autograder/nbgrader_config.py).
    config_option = f"--JupyterApp.config_file={root / 'nbgrader_config'}"
    run(
        [nbgrader, "generate_assignment", assignment, config_option],
        cwd=root,
        env=env,
        log=root / "generate_assignment.log",
        what=f"nbgrader generate_assignment {assignment}",
    )
    if not notebook_in(root, "release", assignment).is_file():
        raise BenchmarkError(f"nbgrader generate_assignment did not write {notebook_in(root, 'release', assignment)}")
    return config_option, db_url


def mutants_in_turn(assignment: str) -> list:
    """The assignment's classic bugs (MUTANTS of tests/psN_submissions.py), the first bug
    of each part it breaks first, so that a few wrong submissions break different parts."""
    module = importlib.import_module(f"{assignment.split('_')[0]}_submissions")
    if getattr(module, "ASSIGNMENT", None) != assignment:
        raise BenchmarkError(f"tests/{module.__name__}.py is not the submissions module of {assignment}")
    firsts, parts = [], set()
    for mutant in module.MUTANTS:
        if mutant.loses[0] not in parts:
            firsts.append(mutant)
            parts.add(mutant.loses[0])
    return firsts + [mutant for mutant in module.MUTANTS if mutant not in firsts]


def make_submissions(root: Path, count: int, release: Path, assignment: str = ASSIGNMENT) -> list[Student]:
    """`count` submissions of `assignment` in root/submitted/, correct, wrong and stub in
    turn; a stub is a copy of `release`, a wrong one the solution with a mutant's edits
    applied as the tests apply them (notebook_edits)."""
    import nbformat
    from notebook_edits import Submission, edited_notebook

    mutants = mutants_in_turn(assignment)
    students = []
    for index in range(count):
        kind = KINDS[index % len(KINDS)]
        student = Student(f"s{index + 1:02d}_{kind}", kind)
        target = notebook_in(root / "submitted" / student.student_id, "", assignment)
        target.parent.mkdir(parents=True)
        if kind == "stub":
            shutil.copyfile(release, target)
        else:
            edits = []
            if kind == "wrong":
                mutant = mutants[(index // len(KINDS)) % len(mutants)]
                student.detail, edits = mutant.name, list(mutant.edits)
            nbformat.write(edited_notebook(assignment, Submission(student.student_id, edits=edits)), target)
        students.append(student)
    return students


# How this grader is run for each of COMMANDS[1:]: the options after the submissions.
GRADER_OPTIONS = {COMMANDS[1]: ["--workers", 1], COMMANDS[2]: ["--workers", 2], COMMANDS[3]: ["--cluster", "local:2"]}


@dataclass
class Setup:
    """One built course: its folder, nbgrader's options for it and its students."""

    folder: Path
    config_option: str
    db_url: str
    students: list[Student]


def build(tmp: Path, assignment: str, count: int, nbgrader: Path, env: dict) -> Setup:
    """An nbgrader course of `count` submissions of `assignment` in tmp/<assignment>-<count>."""
    folder = tmp / f"{assignment}-{count}"
    (folder / "nbgrader").mkdir(parents=True)
    print(f"[{assignment}] building an nbgrader course with {count} submissions ...", flush=True)
    config_option, db_url = make_course(folder / "nbgrader", nbgrader, env, assignment)
    release = notebook_in(folder / "nbgrader", "release", assignment)
    return Setup(folder, config_option, db_url, make_submissions(folder / "nbgrader", count, release, assignment))


def time_command(label: str, setup: Setup, assignment: str, repeat: int, nbgrader: Path, env: dict):
    """Run the command `label` (one of COMMANDS) on the course `setup`; return its seconds
    and the scores it gave."""
    course, tmp = setup.folder / "nbgrader", setup.folder
    if label == COMMANDS[0]:
        seconds = run(
            [nbgrader, "autograde", assignment, "--force", setup.config_option],
            cwd=course,
            env=env,
            log=tmp / f"nbgrader-{repeat}.log",
            what=f"nbgrader autograde {assignment}",
        )
        return seconds, nbgrader_scores(course, setup.db_url, assignment, setup.students)
    options = GRADER_OPTIONS[label]
    name = f"ours-{options[1]}-{repeat}".replace(":", "")
    report, log = tmp / f"{name}.json", tmp / f"{name}.log"
    command = [sys.executable, "-m", "autograder", "grade", assignment, course / "submitted"]
    seconds = run(
        [*command, "--course", tmp / name, *options, "--json", report],
        cwd=tmp,
        env=env,
        log=log,
        what=f"python -m autograder grade {assignment} {' '.join(map(str, options))}",
    )
    if "WITHOUT namespaces" in log.read_text(errors="replace"):
        print(f"\n    note: the grader's workers ran without namespaces (not root?); see {log}", flush=True)
    return seconds, our_scores(report)


def measure_assignment(args, tmp: Path, assignment: str) -> Course:
    """Time the four commands on a course of N/2 and one of N submissions of `assignment`,
    `args.repeats` times: each repeat runs every command on both courses, one after the
    other (the smaller first in odd repeats), so that the machine's drifting speed falls
    on both sizes alike and the marginal cost (their difference) stays honest."""
    nbgrader, alembic = find_tool("nbgrader"), find_tool("alembic")
    env = tool_environment([nbgrader, alembic])
    setups = [build(tmp, assignment, count, nbgrader, env) for count in (args.submissions // 2, args.submissions)]
    for setup in setups:
        counts = ", ".join(f"{sum(s.kind == k for s in setup.students)} {k}" for k in KINDS)
        print(f"[{assignment}] a course of {len(setup.students)} submissions: {counts}", flush=True)
    measured = [[Measurement(label) for label in COMMANDS] for _ in setups]
    for repeat in range(1, args.repeats + 1):
        for index, label in enumerate(COMMANDS):
            for size in (0, 1) if repeat % 2 else (1, 0):
                setup = setups[size]
                tag = f"[{assignment}, {len(setup.students)} submissions, {repeat}/{args.repeats}]"
                print(f"{tag} {label} ...", end=" ", flush=True)
                seconds, scores = time_command(label, setup, assignment, repeat, nbgrader, env)
                measured[size][index].seconds.append(seconds)
                measured[size][index].scores.append(scores)
                print(f"{seconds:.1f} s", flush=True)
    return Course(assignment, measured[0], measured[1], setups[0].students, setups[1].students)


def report(course: Course, repeats: int) -> list[str]:
    """Print one assignment's times, marginal costs and scores; return the disagreements."""
    print_times(course, repeats)
    print_marginal(course)
    problems = print_scores(course.large, course.students)
    print(f"and on the course of {len(course.fewer)} submissions: ", end="")
    return problems + print_scores(course.small, course.fewer, table=False)


# --- main -----------------------------------------------------------------------------


def parse_arguments(argv) -> argparse.Namespace:
    from autograder import config

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--assignments",
        nargs="+",
        choices=list(config.ASSIGNMENTS),
        default=list(config.ASSIGNMENTS),
        metavar="A",
        help="the assignments to measure, in this order (default: every one: " + ", ".join(config.ASSIGNMENTS) + ")",
    )
    parser.add_argument(
        "--submissions",
        type=positive_int,
        default=DEFAULT_SUBMISSIONS,
        help="how many submissions of each assignment, correct, wrong and stub in turn "
        f"(default {DEFAULT_SUBMISSIONS}); a course of half as many is graded too",
    )
    # These machines' speed swings by a quarter within a minute: more repeats, steadier medians.
    parser.add_argument(
        "--repeats",
        type=positive_int,
        default=DEFAULT_REPEATS,
        help=f"time each command this many times, in turn, and take the median (default {DEFAULT_REPEATS})",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"--submissions {QUICK['submissions']} --repeats {QUICK['repeats']}, to try it",
    )
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder (logs, courses) and say where")
    args = parser.parse_args(argv)
    if args.quick:
        args.submissions, args.repeats = QUICK["submissions"], QUICK["repeats"]
    if args.submissions < 2:
        parser.error("--submissions: at least 2 (a course of half as many is graded too)")
    args.assignments = list(dict.fromkeys(args.assignments))
    return args


def main(argv=None) -> int:
    try:
        import distributed  # noqa: F401
        import nbformat  # noqa: F401
        import nbgrader  # noqa: F401

        from autograder import config
    except ImportError as error:
        print(
            f"error: {error}; run this script with the Python of the virtualenv that has the project "
            "installed (`make venv` creates .venv)",
            file=sys.stderr,
        )
        return 2
    args = parse_arguments(argv)

    tmp = Path(tempfile.mkdtemp(prefix="grading-benchmark-"))
    start = time.perf_counter()
    courses: list[Course] = []
    problems: list[str] = []
    try:
        for index, assignment in enumerate(args.assignments, start=1):
            print(f"\n=== {assignment} ({index}/{len(args.assignments)}) ===", flush=True)
            began = time.perf_counter()
            course = measure_assignment(args, tmp, assignment)
            print(f"[{assignment}] measured in {(time.perf_counter() - began) / 60:.1f} min", flush=True)
            # Printed at once, so that what was measured survives a Ctrl-C during the next.
            problems += [f"{assignment}: {line}" for line in report(course, args.repeats)]
            courses.append(course)
        print_overview(courses)
        print_estimate(courses, len(config.ASSIGNMENTS))
        print(f"\nthe whole run took {(time.perf_counter() - start) / 60:.1f} min")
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
    if problems:
        print(f"\n{len(problems)} disagreement(s), listed above per assignment")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
