"""This checkout's grader against another checkout's, on the same class, measured in one run.

    python benchmarks/checkouts.py --other PYTHON [--submissions 48] [--repeats 3]

PYTHON is the virtualenv Python of another checkout of the project (an earlier commit,
say, with `make venv` run there): its `python -m autograder` is that checkout's grader.
In a temporary folder this builds the class `grading.py` builds (correct, wrong and stub
submissions of ps1_mdp_review in turn, in nbgrader's submitted/ layout) and times the
whole command `python -m autograder grade` of both checkouts on it, with 1 and with 2
grading processes, `--repeats` times each, the two checkouts in turn and the one that
goes first alternating from round to round. It prints the median seconds and the ratio
this / other for each number of grading processes (1 means no change; above 1, this
checkout is slower), with the ratio of every round, and exits 1 if the two gave any
submission a different score. Run it as root, as the grader runs for real.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
from pathlib import Path

from grading import ASSIGNMENT, BenchmarkError, make_submissions, positive_int, run

REPO_ROOT = Path(__file__).resolve().parent.parent
WORKER_COUNTS = (1, 2)


def scores(report: Path) -> dict:
    """Each student's score, from a `--json` report."""
    return {student: row["score"] for student, row in json.loads(report.read_text())["students"].items()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--other", type=Path, required=True, help="the other checkout's virtualenv Python")
    parser.add_argument("--submissions", type=positive_int, default=48)
    parser.add_argument("--repeats", type=positive_int, default=3)
    args = parser.parse_args(argv)
    if not args.other.exists():
        parser.error(f"{args.other} does not exist: give the other checkout's .venv/bin/python")
    pythons = {"this": Path(sys.executable), "other": args.other}
    tmp = Path(tempfile.mkdtemp(prefix="grader-checkouts-"))
    try:
        release = REPO_ROOT / "exercises" / ASSIGNMENT / f"{ASSIGNMENT}.ipynb"
        make_submissions(tmp, args.submissions, release)
        seconds = {(side, workers): [] for side in pythons for workers in WORKER_COUNTS}
        given = {}
        for repeat in range(args.repeats):
            order = list(pythons) if repeat % 2 == 0 else list(reversed(pythons))
            for workers in WORKER_COUNTS:
                for side in order:
                    name = f"{side}-{workers}w-{repeat + 1}"
                    print(
                        f"[{repeat + 1}/{args.repeats}] {side} checkout, {workers} worker(s) ...", end=" ", flush=True
                    )
                    seconds[side, workers].append(
                        run(
                            [
                                pythons[side],
                                "-m",
                                "autograder",
                                "grade",
                                ASSIGNMENT,
                                tmp / "submitted",
                                "--course",
                                tmp / name,
                                "--workers",
                                workers,
                                "--json",
                                tmp / f"{name}.json",
                            ],
                            cwd=tmp,
                            env=None,
                            log=tmp / f"{name}.log",
                            what=f"the {side} checkout's grader",
                        )
                    )
                    given[name] = scores(tmp / f"{name}.json")
                    print(f"{seconds[side, workers][-1]:.1f} s", flush=True)
        print(f"\nmedian of {args.repeats} run(s), {args.submissions} submissions")
        for workers in WORKER_COUNTS:
            this, other = seconds["this", workers], seconds["other", workers]
            rounds = ", ".join(f"{a / b:.2f}" for a, b in zip(this, other))
            print(
                f"{workers} worker(s): this {statistics.median(this):.1f} s, other {statistics.median(other):.1f} s; "
                f"time ratio this / other: {statistics.median(this) / statistics.median(other):.3f} "
                f"(rounds: {rounds})"
            )
        first = next(iter(given.values()))
        disagreements = sorted(
            {student for run_scores in given.values() for student in first if run_scores.get(student) != first[student]}
        )
        if disagreements:
            print(f"the checkouts' scores differ for: {', '.join(disagreements)}")
            return 1
        print("every run gave every submission the same score")
        return 0
    except BenchmarkError as error:
        print(f"\n{error}", file=sys.stderr)
        return 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
