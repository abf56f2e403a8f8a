"""Where a submission's time goes in the trusted grader, and the share of it that is overhead, per assignment.

    python benchmarks/breakdown.py [--assignments A ...] [--repeats 3]

Run it as root with the project's virtualenv Python, so the workers get their namespaces. It
all runs in this process, on one CPU, as a grading process of `grade --workers N` does (a
Grader with `cpu=`; torch on one thread, as in the workers). Per assignment: the start-up a
command pays once (imports and kit in a fresh interpreter, the zygote to its first worker's
hello, `Grader.warm_up`); then a further submission of the solution notebook (the reference's
answers memoised, as for every submission but the first), its calls timed and its requests
counted by wrappers from outside: the worker's fork (`Worker.launch`), the student's cells
(`Worker.start`), each hidden part (`Grader._run_part`), recording (`gradebook.Recorder`, a
temporary gradebook) and the rest. Beside it, its own computation: the same cells and parts
in this process, plain nbgrader's way (the cells executed into a namespace, each check asking
`KernelSession`s of it and of the reference's, memoised as the grader's is), the environment's
steps included. Overhead is the total less that. Each is measured `--repeats` times in turn,
and each number is a median. Per part: its round trips to the student's worker (`trips`), the
calls they carried, its trips to the reference's (`ref`), the overhead per round trip. Then
one trivial request through a worker, a KernelSession and a raw pipe between two processes
(what the machine charges), and per assignment its overhead share and its largest item.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import random
import subprocess
import sys
import tempfile
import time
import warnings
from collections import Counter
from pathlib import Path
from statistics import median

REPO_ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO_ROOT))
sys.dont_write_bytecode = True
# One thread for the numeric libraries, as the workers have (sandbox/limits.py), before numpy is imported.
os.environ.update(MPLBACKEND="Agg", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
sys.modules.setdefault("rfc3987_syntax", None)  # as the command does (autograder/DESIGN.md)

import torch  # noqa: E402

from autograder import config, gradebook, gradebook_db  # noqa: E402
from autograder.__main__ import positive_int  # noqa: E402  (the grader's own option check)
from autograder.errors import GraderError, SandboxWarning  # noqa: E402
from autograder.grader import Grader  # noqa: E402
from autograder.hidden.common import Failed  # noqa: E402
from autograder.in_kernel import reference_namespace  # noqa: E402
from autograder.kit import AssignmentKit  # noqa: E402
from autograder.notebook import build_program  # noqa: E402
from autograder.sandbox import Limits, Worker, Zygotes, on_cpus  # noqa: E402
from autograder.session import KernelSession, WorkerSession  # noqa: E402
from sandbox_worker import wire  # noqa: E402

TARGET_SHARE = 0.10  # the target: overhead at most a tenth of a submission
TRIPS_CALLS_REF = (("trips", "student"), ("calls", "student"), ("trips", "reference"))
FORK, CELLS, RECORDING, REST = "worker fork (Worker.launch)", "student's cells (Worker.start)", "recording", "the rest"


class BenchmarkError(Exception):
    """Something the benchmark cannot go on without; the message says what to fix."""


def wall(function, count: int = 1) -> float:
    """Seconds of `count` calls of `function`."""
    began = time.perf_counter()
    for _ in range(count):
        function()
    return time.perf_counter() - began


class Tally:
    """One grading's seconds by phase; its round trips and their calls by (worker origin, part)."""

    def __init__(self):
        self.seconds, self.trips, self.calls = Counter(), Counter(), Counter()
        self.part: str | None = None  # the part being graded, while one is
        self.result = None

    @contextlib.contextmanager
    def timing(self, phase):
        began = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[phase] += time.perf_counter() - began


class Watch:
    """Wrappers around `Worker.launch`, `.start` and `.request` for a `with`, adding to `tally` when
    it is set. Plain functions, not mocks: a round trip costs 100 us or more, a wrapper under 1."""

    def __init__(self):
        self.tally: Tally | None = None

    def __enter__(self) -> Watch:
        self._originals = {name: getattr(Worker, name) for name in ("launch", "start", "request")}
        launch, start, request = self._originals.values()

        def timed_launch(worker, *args, **kwargs):  # the grader launches a worker before it starts it
            with self.tally.timing(FORK) if self.tally else contextlib.nullcontext():
                return launch(worker, *args, **kwargs)

        def timed_start(worker, *args, **kwargs):  # the student's: a reference's restart is in "the rest"
            with self.tally.timing(CELLS) if self.tally and worker.origin == "student" else contextlib.nullcontext():
                return start(worker, *args, **kwargs)

        def counted_request(worker, op, *args, **kwargs):
            if (tally := self.tally) is not None:
                tally.trips[worker.origin, tally.part] += 1
                tally.calls[worker.origin, tally.part] += len(op["ops"]) if op.get("op") == "batch" else 1
            return request(worker, op, *args, **kwargs)

        Worker.launch, Worker.start, Worker.request = timed_launch, timed_start, counted_request
        return self

    def __exit__(self, *exc_info) -> None:
        Worker.launch, Worker.start, Worker.request = self._originals.values()


class TimedGrader(Grader):
    """A Grader whose hidden parts are timed into its watch's tally."""

    watch: Watch

    def _run_part(self, grade_id, *args, **kwargs):
        tally = self.watch.tally or Tally()  # outside a measured grading, one nobody reads
        tally.part = grade_id
        try:
            with tally.timing(("part", grade_id)):
                return super()._run_part(grade_id, *args, **kwargs)
        finally:
            tally.part = None


def in_worker(grader: TimedGrader, recorder, notebook: Path, student_id: str) -> Tally:
    """Grade `notebook` and record its result; where the time went."""
    tally = grader.watch.tally = Tally()
    began = time.perf_counter()
    try:
        tally.result = grader.grade(student_id, notebook)
        with tally.timing(RECORDING):
            recorder.record(tally.result)
    finally:
        grader.watch.tally = None
    total = time.perf_counter() - began
    tally.seconds[REST] = total - sum(tally.seconds.values())  # the phases timed so far
    tally.seconds["total"] = total
    return tally


class MemoKernelSession(KernelSession):
    """A KernelSession that remembers what it computed under a hidden test's key, in
    `memo`, as the grader's reference `WorkerSession` does."""

    def __init__(self, namespace: dict, memo: dict, origin: str = "reference"):
        super().__init__(namespace, origin=origin)
        self._memo = memo

    def memo(self, key, compute):
        return self._memo[key] if key in self._memo else self._memo.setdefault(key, compute())


def in_process(kit: AssignmentKit, cells: list[str], memo: dict, cpu: int, seed: int = 0) -> dict:
    """Run `cells` into a fresh namespace and every hidden part against it, as the grader
    asks them (the needed names, the seed, the check), on `cpu`; seconds by phase."""
    seconds = {}
    with on_cpus({cpu}), contextlib.redirect_stdout(io.StringIO()):
        namespace = {"__name__": "__main__"}
        began = time.perf_counter()
        for index, code in enumerate(cells):
            exec(compile(code, f"<{kit.name} cell {index}>", "exec"), namespace)
        seconds[CELLS] = time.perf_counter() - began
        for part in kit.assignment.parts:
            hidden, rng = kit.parts[part.grade_id], random.Random(f"{seed}:{part.grade_id}")
            student = KernelSession(namespace, origin="student")
            reference = MemoKernelSession(reference_namespace(kit.name), memo)
            began = time.perf_counter()
            try:
                for name in hidden.needs:
                    student.exists(name)
                student.seed(rng.randrange(2**31))
                hidden.check(student, reference, rng)
            except Failed as failure:
                raise BenchmarkError(f"the solution failed part {part.grade_id} in this process: {failure}") from None
            seconds[("part", part.grade_id)] = time.perf_counter() - began
    return seconds


IMPORTS = (
    "import os, sys; sys.modules.setdefault('rfc3987_syntax', None)\n"
    "import autograder.__main__, autograder.pool, autograder.gradebook, autograder.kit\n"
    "autograder.kit.AssignmentKit.load({name!r}); os._exit(0)"
)


def startup(kit: AssignmentKit, cpu: int) -> dict[str, float]:
    """Seconds of each start-up step a grading command pays once."""
    command = [sys.executable, "-I", "-B", "-c", IMPORTS.format(name=kit.name)]
    seconds = {"imports and the kit (fresh interpreter)": wall(lambda: subprocess.run(command, check=True))}
    with Zygotes() as zygotes:
        with Worker(Limits(), zygotes=zygotes, preload=kit.preload, name="startup") as worker:
            seconds["zygote start, to its first worker's hello"] = wall(lambda: worker.start([]))
        with contextlib.closing(Grader(kit, zygotes=zygotes, cpu=cpu)) as grader:
            seconds["Grader.warm_up (spare worker, reference)"] = wall(grader.warm_up)
    return seconds


def fork(kit: AssignmentKit, zygotes: Zygotes, cpu: int) -> float:
    """Seconds from a worker's launch on the warm zygote (from any CPU) to its hello, on `cpu`."""
    with Worker(Limits(), zygotes=zygotes, preload=kit.preload, name="fork", cpu=cpu) as worker:
        began = time.perf_counter()
        worker.launch()
        with on_cpus({cpu}):
            worker.start([])
        return time.perf_counter() - began


def measure(name: str, repeats: int, cpu: int, watch: Watch) -> dict:
    """Start-up, further submissions and their own computation, side by side; medians."""
    kit, notebook = AssignmentKit.load(name), config.source_notebook(name)
    cells, memo = build_program(kit.assignment, notebook).cells, {}
    runs: dict[str, list] = {"startup": [], "worker": [], "own": [], "fork": []}
    with tempfile.TemporaryDirectory(prefix="breakdown-") as folder, Zygotes() as zygotes:
        db_url = gradebook_db.db_url(Path(folder) / "course")
        gradebook.ensure_assignment(name, name, notebook, db_url)
        recorder = gradebook.Recorder(db_url, assignment=name, notebook=name, source=notebook)
        with contextlib.closing(TimedGrader(kit, zygotes=zygotes, cpu=cpu)) as grader, recorder:
            grader.watch = watch
            grader.warm_up()
            first = in_worker(grader, recorder, notebook, "first")  # the reference computes its answers
            in_process(kit, cells, memo, cpu)  # and here too, once
            failed = [f"{p}: {r.message}" for p, r in first.result.parts.items() if r.status != "passed"]
            if failed:
                raise BenchmarkError(f"the grader did not pass the solution of {name}: {'; '.join(failed)}")
            for repeat in range(repeats):
                ways = [
                    lambda: runs["worker"].append(in_worker(grader, recorder, notebook, f"further-{repeat}")),
                    lambda: runs["own"].append(in_process(kit, cells, memo, cpu)),
                ]
                for way in ways if repeat % 2 == 0 else ways[::-1]:
                    way()
                runs["fork"].append(fork(kit, zygotes, cpu))
                runs["startup"].append(startup(kit, cpu))
    return summarise(kit, runs, first.seconds["total"])


def summarise(kit: AssignmentKit, runs: dict, first_seconds: float) -> dict:
    """The medians: of the start-up steps; of each phase as a row (label, seconds in the worker,
    here (None: all overhead), then for a part its trips, calls and reference trips)."""
    tallies, owns = runs["worker"], runs["own"]
    rows = []
    for phase in [FORK, CELLS, *(("part", part.grade_id) for part in kit.assignment.parts), RECORDING, REST]:
        worker = median([t.seconds[phase] for t in tallies])
        own = median([o[phase] for o in owns]) if phase in owns[0] else None
        if isinstance(phase, tuple):
            counts = [median([getattr(t, kind)[who, phase[1]] for t in tallies]) for kind, who in TRIPS_CALLS_REF]
            rows.append((f"part {phase[1]} (Grader._run_part)", worker, own, *counts))
        else:
            rows.append((phase, worker, own, None, None, None))
    total, own = median([t.seconds["total"] for t in tallies]), median([sum(o.values()) for o in owns])
    return {
        "name": kit.name,
        "startup": {step: median([s[step] for s in runs["startup"]]) for step in runs["startup"][0]},
        "rows": rows,
        "total": total,
        "own": own,
        "share": (total - own) / total,
        "fork": median(runs["fork"]),
        "first": first_seconds,
    }


COLUMNS = (("worker s", 9), ("here s", 8), ("ratio", 6), ("trips", 7), ("calls", 8), ("ref", 5), ("us/trip", 8))


def print_table(summary: dict, repeats: int) -> None:
    print(f"\n{summary['name']}: the solution notebook as a further submission, medians of {repeats}")
    print(f"  {'start-up, paid once per command':<44} {'seconds':>9}")
    for step, seconds in summary["startup"].items():
        print(f"    {step:<42} {seconds:9.3f}")
    print(f"  {'a further submission':<44}" + "".join(f" {name:>{width}}" for name, width in COLUMNS))
    for label, worker, own, trips, calls, reference_trips in summary["rows"]:
        line = f"    {label:<42} {worker:9.3f}"
        if own is not None:
            line += f" {own:8.3f} {worker / own if own else float('nan'):6.2f}"
        if trips is not None:
            per_trip = (worker - own) / (trips + reference_trips) * 1e6 if trips + reference_trips else float("nan")
            line += f" {trips:7.0f} {calls:8.0f} {reference_trips:5.0f} {per_trip:8.0f}"
        print(line)
    total, own = summary["total"], summary["own"]
    print(f"    {'total':<42} {total:9.3f}")
    print(f"  own computation (the cells and parts here)   {own:9.3f}")
    print(f"  overhead = total - own computation           {total - own:9.3f}  {summary['share']:.0%} of the total")
    print(f"  the first submission, whose reference computes its answers: {summary['first']:.2f} s")
    print(f"  a worker's fork, to its hello: {summary['fork']:.3f} s (paid ahead, beside the last submission)")


def largest_overhead(summary: dict) -> str:
    """The phase whose time in the worker exceeds its own computation by the most."""
    label, worker, own, trips, calls, reference_trips = max(summary["rows"], key=lambda row: row[1] - (row[2] or 0))
    said = f"{label}, {worker - (own or 0.0):.2f} s over its own computation"
    if trips is not None:
        said += f", in {trips + reference_trips:.0f} round trips carrying {calls:.0f} calls"
    return said


ECHO = "import os\nwhile data := os.read(0, 65536):\n    os.write(1, data)\n"


def pipe_round_trip(echo: subprocess.Popen, line: bytes) -> None:
    """Send `line` to a process that echoes it, and read it back."""
    os.write(echo.stdin.fileno(), line)
    got = b""
    while not got.endswith(b"\n"):
        got += os.read(echo.stdout.fileno(), 65536)


def request_costs(repeats: int, cpu: int, count: int = 2000) -> None:
    """One `exists` request through a worker, a KernelSession, and a raw pipe round trip."""
    op = {"op": "exists", "name": "x"}
    line = wire.dumps({**op, "id": 1}) + b"\n"  # what a worker's request puts on its pipe
    command = [sys.executable, "-I", "-c", ECHO]  # started on `cpu`, as the worker is
    with (
        on_cpus({cpu}),
        subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE) as echo,
        Zygotes() as zygotes,
        Worker(Limits(), zygotes=zygotes, preload=(), name="requests", cpu=cpu) as worker,
    ):
        worker.start(["x = 1"])
        session, kernel = WorkerSession(worker), KernelSession({"x": 1})
        session.timeout = 10.0
        ways = {
            "raw pipe round trip, two Python processes": lambda: pipe_round_trip(echo, line),
            "KernelSession.exists (this process)": lambda: kernel.exists("x"),
            "Worker.request exists": lambda: worker.request(op, timeout=10),
            "WorkerSession.exists (as a hidden test asks)": lambda: session.exists("x"),
        }
        times = {name: [] for name in ways}
        for repeat in range(repeats):  # in turn, the first alternating
            for name in ways if repeat % 2 == 0 else list(ways)[::-1]:
                times[name].append(wall(ways[name], count) / count)
    print(f"\none trivial request, all on CPU {cpu} (median of {repeats} x {count})")
    raw = median(times["raw pipe round trip, two Python processes"])
    for name, values in times.items():
        print(f"  {name:<46} {median(values) * 1e6:8.1f} us  x{median(values) / raw:6.2f}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    known = list(config.ASSIGNMENTS)  # argparse names them all when one is not
    parser.add_argument("--assignments", nargs="+", choices=known, default=known, help="default: every one")
    parser.add_argument("--repeats", type=positive_int, default=3, help="measurements of each, taken in turn")
    args = parser.parse_args(argv)
    if os.geteuid() != 0:
        note = "the workers run WITHOUT namespaces (limits only), so their fork and round trips differ"
        print(f"note: not root: {note} from a real grading's; measuring anyway", file=sys.stderr)
        warnings.simplefilter("ignore", SandboxWarning)  # said once, above, not once per worker
    torch.set_num_threads(1)  # as the workers run
    cpu = sorted(os.sched_getaffinity(0))[0]  # the first grading process's CPU
    print(
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {len(os.sched_getaffinity(0))} CPUs, "
        f"Python {sys.version.split()[0]}, as uid {os.geteuid()}, load average {os.getloadavg()[0]:.1f}; "
        f"grading on CPU {cpu}, medians of {args.repeats}"
    )
    began, summaries = time.perf_counter(), []
    try:
        # The solution's cells run here too: whatever they write goes to a folder of their own.
        with tempfile.TemporaryDirectory(prefix="breakdown-cwd-") as cwd, contextlib.chdir(cwd):
            with Watch() as watch:
                for name in args.assignments:
                    summaries.append(measure(name, args.repeats, cpu, watch))
                    print_table(summaries[-1], args.repeats)
            request_costs(args.repeats, cpu)  # with no wrapper around Worker.request
    except (BenchmarkError, GraderError) as error:
        print(f"\nerror: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\ninterrupted", file=sys.stderr)
        return 130
    print()
    for summary in summaries:
        print(
            f"{summary['name']:<28} overhead share {summary['share']:.0%} (target {TARGET_SHARE:.0%}); "
            f"largest overhead item: {largest_overhead(summary)}"
        )
    print(f"\n{time.perf_counter() - began:.0f} s in all")
    return 0


if __name__ == "__main__":
    sys.exit(main())
