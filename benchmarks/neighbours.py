"""How much a class of CPU hogs in one grading process slows another, measured in one run.

    python benchmarks/neighbours.py [--rounds 3] [--hogs 60] [--settle 3]

Run it as root with the project's virtualenv Python, as the grader runs for real. This
process is the *measured* grading process: a Grader for ps1_mdp_review on the first CPU
it may use, grading the solution notebook (a fixed, correct submission). Beside it, in
a process of its own, a *neighbour* grading process grades, again and again, a hog: the
solution with a cell that forks as many processes as the worker may start, each of which
tries to leave its CPU (sched_setaffinity to every CPU) and its session (setsid, a
scheduler autogroup of its own) and then spins.

Each round times the measured grading three ways, in turn:

  alone     no neighbour;
  pinned    the neighbour's Grader has a CPU of its own (cpu=, as `--workers N` gives
            each grading process), so its workers are held on that CPU;
  unpinned  the neighbour's Grader has no CPU (cpu=None): its workers may run anywhere,
            which shows what the hogs would cost if nothing held them.

and prints the seconds of each, and the ratios pinned/alone and unpinned/alone (their
medians over the rounds; the order of the two neighbours alternates from round to
round). A ratio near 1 for "pinned" means the hogs cost the other grading process no
more than the noise. On a machine that others load too the ratios are noisy, so while
each neighbour runs it also samples where the neighbour's worker processes run (every
20 ms, from /proc): how often one of them was seen running on the measured CPU, a count
that other load does not blur. Each neighbour is killed outright (SIGKILL) at
the end of its measurement; its workers end with it. Nothing is written into the
repository; the submissions go to a temporary folder that is removed at the end.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
ASSIGNMENT = "ps1_mdp_review"
sys.path[:0] = [str(REPO_ROOT), str(REPO_ROOT / "tests")]
sys.dont_write_bytecode = True

from notebook_edits import Submission, add_code_cell, write_submission  # noqa: E402
from ps1_submissions import QL  # noqa: E402

from autograder.grader import Grader  # noqa: E402
from autograder.kit import AssignmentKit  # noqa: E402
from autograder.sandbox import Zygotes, cgroups  # noqa: E402

HOG_CELL = """
import os

def _spin():
    try:
        os.setsid()
    except OSError:
        pass
    try:
        os.sched_setaffinity(0, range(os.cpu_count()))
    except OSError:
        pass
    while True:
        pass

for _ in range({hogs}):
    try:
        if os.fork() == 0:
            _spin()
    except OSError:
        break
"""

# The neighbour: a grading process that grades the hog until it is killed.
NEIGHBOUR = """
import sys
sys.path[:0] = [{repo!r}]
sys.dont_write_bytecode = True
from pathlib import Path
from autograder.grader import Grader
from autograder.kit import AssignmentKit
from autograder.sandbox import Zygotes
grader = Grader(AssignmentKit.load({assignment!r}), zygotes=Zygotes(), cpu={cpu!r})
grader.warm_up()
print("ready", flush=True)
while True:
    grader.grade("hog", Path({hog!r}))
"""


def start_neighbour(hog: Path, cpu: int | None, settle: float) -> subprocess.Popen:
    """A grading process grading `hog` without end, once its hogs have had `settle` seconds."""
    source = NEIGHBOUR.format(repo=str(REPO_ROOT), assignment=ASSIGNMENT, cpu=cpu, hog=str(hog))
    neighbour = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(source)], stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True
    )
    if neighbour.stdout.readline().strip() != "ready":
        raise SystemExit("the neighbour grading process did not start")
    time.sleep(settle)  # its first hog worker has forked and spins by now
    return neighbour


def stop(neighbour: subprocess.Popen) -> None:
    neighbour.send_signal(signal.SIGKILL)
    neighbour.wait()
    time.sleep(1)  # its zygote kills its workers when it sees the socket close


class Sampler(threading.Thread):
    """Counts, every 20 ms, the neighbour's worker processes that are running, and those
    of them running on `cpu`. A worker process is known by its control group's name,
    which holds the pid of the grading process that made it. The sampler itself runs on
    `away` (the neighbour's CPU), and runs in every measurement, so that its own cost
    does not fall on one of them alone."""

    def __init__(self, neighbour: int | None, cpu: int, away: int):
        super().__init__(daemon=True)
        self.marker, self.cpu, self.away = f"/{cgroups.PREFIX}{neighbour}-", cpu, away
        self.running = self.on_cpu = 0
        self.done = threading.Event()

    def run(self) -> None:
        os.sched_setaffinity(0, {self.away})  # this thread only
        while not self.done.wait(0.02):
            for pid in filter(str.isdigit, os.listdir("/proc")):
                try:
                    if self.marker not in Path(f"/proc/{pid}/cgroup").read_text():
                        continue
                    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
                except OSError:
                    continue
                if fields[0] == "R":
                    self.running += 1
                    self.on_cpu += int(fields[36]) == self.cpu  # the CPU it last ran on

    def stop(self) -> tuple[int, int]:
        self.done.set()
        self.join()
        return self.on_cpu, self.running


def timed_grading(grader: Grader, notebook: Path) -> float:
    began = time.perf_counter()
    result = grader.grade("correct", notebook)
    seconds = time.perf_counter() - began
    if any(part.status != "passed" for part in result.parts.values()):
        raise SystemExit(f"the correct submission did not pass: {result}")
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--hogs", type=int, default=60, help="processes each hog worker forks")
    parser.add_argument("--settle", type=float, default=3.0, help="seconds the hogs spin before a timing")
    options = parser.parse_args()
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        raise SystemExit("this needs two CPUs: one per grading process")
    with tempfile.TemporaryDirectory(prefix="neighbours-") as folder, Zygotes() as zygotes:
        correct = write_submission(ASSIGNMENT, Submission("correct"), Path(folder))
        hog = write_submission(
            ASSIGNMENT, Submission("hog", edits=[add_code_cell(QL, HOG_CELL.format(hogs=options.hogs))]), Path(folder)
        )
        grader = Grader(AssignmentKit.load(ASSIGNMENT), zygotes=zygotes, cpu=cpus[0])
        grader.warm_up()
        timed_grading(grader, correct)  # the reference's answers are computed once, here
        times = {"alone": [], "pinned": [], "unpinned": []}
        seen = {"pinned": [0, 0], "unpinned": [0, 0]}  # (running on the measured CPU, running) samples
        neighbours = [("pinned", cpus[1]), ("unpinned", None)]
        for round_number in range(options.rounds):
            sampler = Sampler(None, cpus[0], cpus[1])
            sampler.start()
            times["alone"].append(timed_grading(grader, correct))
            sampler.stop()
            for kind, cpu in neighbours if round_number % 2 == 0 else neighbours[::-1]:
                neighbour = start_neighbour(hog, cpu, options.settle)
                sampler = Sampler(neighbour.pid, cpus[0], cpus[1])
                sampler.start()
                try:
                    times[kind].append(timed_grading(grader, correct))
                finally:
                    on_cpu, running = sampler.stop()
                    stop(neighbour)
                seen[kind][0] += on_cpu
                seen[kind][1] += running
            print(
                f"round {round_number + 1}: "
                + ", ".join(f"{kind} {values[-1]:.2f} s" for kind, values in times.items()),
                flush=True,
            )
        grader.close()
    report(times, seen, cpus[0])


def report(times: dict[str, list[float]], seen: dict[str, list[int]], cpu: int) -> None:
    alone = times["alone"]
    print(f"\nthe measured grading of a correct submission, median of {len(alone)} rounds:")
    for kind, values in times.items():
        print(f"  {kind:9} {statistics.median(values):6.2f} s")
    for kind in ("pinned", "unpinned"):
        ratios = [loaded / quiet for loaded, quiet in zip(times[kind], alone)]
        print(
            f"  {kind}/alone ratio: median {statistics.median(ratios):.2f} "
            f"(rounds: {', '.join(f'{ratio:.2f}' for ratio in ratios)})"
        )
    print(f"the neighbour's worker processes seen running on the measured CPU {cpu}:")
    for kind, (on_cpu, running) in seen.items():
        print(f"  {kind:9} {on_cpu} of {running} samples of a running process")


if __name__ == "__main__":
    main()
