"""The measurements behind the design choices of autograder/DESIGN.md, each as a ratio within one run.

    python benchmarks/design.py [--repeats 5] [--only SECTION ...]

Run it as root with the project's virtualenv Python, as the grader runs for real (the
workers then get their namespaces and control groups). Each section times two ways of
doing one thing, in turn (interleaved, `--repeats` times), and prints the median of each
and their ratio; machines are noisy, so only numbers measured side by side are compared.

  zygote      a worker forked by a warm zygote against a fresh interpreter importing the
              same libraries (the tables' preload, and torch's);
  freeze      a full collection in a process forked after importing torch, its parent's
              objects frozen (as the zygote does) and not;
  pipe_reads  a reply line read off a pipe with the exchange's buffer (what a pipe holds)
              and with one of 1 MiB;
  cpus        a round trip to a worker on the grading process's CPU against one on the
              other CPU (skipped on a machine with one CPU);
  batching    a step of a rollout as two round trips (feedback, then get_action) against
              one batch of both;
  side_by_side  ps3's learning runs in its two towns (the solution's agent, in a worker)
              one after the other against stepped side by side;
  processes   two copies of the grader's own work (encoding and decoding requests) on two
              threads, and on two processes, against one copy alone;
  nbgrader    `import nbgrader.utils` against loading its utils.py on its own;
  ipython     IPython-syntax stripping on the course's code cells and on the worst case
              (magic-looking lines in brackets, at two sizes: linear if the time per line
              stays), beside IPython's own transformer on cells of real magics;
  decoding    a set of keys in groups of MAX_SHARED_HASH per hash value against plain
              distinct keys, and what the cap refuses (keys of one hash) as Python's set
              would build it;
  recorder    recording N students on one gradebook connection against a connection each;
  report      the report file written one student per line against json's indent=;
  startup     the command's start-up choices: nbformat imported with and without the
              `rfc3987_syntax` entry, an interpreter with torch and nbgrader ending with its
              tear-down and with os._exit, and the import of the light modules of
              `autograder/__main__.py` against the grader's and the gradebook's;
  setup       the reference's cells and the same cells as a student's program, for each
              assignment, and the setup limit derived from the reference's.

Measurements that start a fresh interpreter are repeated at most 3 times, so that the
default run stays within about three minutes on two loaded cores. Nothing is written
into the repository; the gradebook goes to a temporary folder.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(REPO_ROOT), str(REPO_ROOT / "tests")]
sys.dont_write_bytecode = True

PYTHON = sys.executable
TABLES = ("numpy", "matplotlib.pyplot", "rlcourse")
TORCH = ("numpy", "torch", "matplotlib.pyplot", "rlcourse")
QUIET = {"MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1", "PATH": os.environ.get("PATH", "/usr/bin:/bin")}


# ---------------------------------------------------------------- reporting


def median(values) -> float:
    return statistics.median(values)


def interleaved(repeats: int, **ways) -> dict[str, list[float]]:
    """Call each of `ways` (name -> function returning seconds) `repeats` times, in turn,
    the first alternating; {name: [seconds, ...]}."""
    names = list(ways)
    times = {name: [] for name in names}
    for round_ in range(repeats):
        order = names if round_ % 2 == 0 else names[::-1]
        for name in order:
            times[name].append(ways[name]())
    return times


def show(
    title: str, times: dict[str, list[float]], *, unit: float = 1.0, unit_name: str = "s", baseline: str | None = None
) -> dict[str, float]:
    """Print the median of each way (in `unit_name`) and its ratio to `baseline` (the first way)."""
    medians = {name: median(values) for name, values in times.items()}
    baseline = baseline or next(iter(medians))
    print(f"\n{title}")
    for name, value in medians.items():
        ratio = value / medians[baseline] if medians[baseline] else float("nan")
        print(f"  {name:<44} {value / unit:10.3f} {unit_name:<3} x{ratio:7.2f}")
    return medians


def heavy(repeats: int) -> int:
    """The repeats of a measurement that starts a fresh interpreter: at most 3."""
    return min(repeats, 3)


def wall(function) -> float:
    began = time.perf_counter()
    function()
    return time.perf_counter() - began


def fresh(code: str, env: dict | None = None) -> float:
    """Wall seconds of a fresh `python -I -B -c code`, start and end included."""
    return wall(
        lambda: subprocess.run(
            [PYTHON, "-I", "-B", "-c", code], check=True, env=env or QUIET, stdout=subprocess.DEVNULL
        )
    )


def timed_inside(code: str, setup: str = "") -> float:
    """Seconds `code` takes inside a fresh interpreter (after `setup`), as it reports them."""
    program = f"{setup}\nimport time\n_t = time.perf_counter()\n{code}\nprint(time.perf_counter() - _t)"
    out = subprocess.run([PYTHON, "-I", "-B", "-c", program], check=True, env=QUIET, capture_output=True, text=True)
    return float(out.stdout.split()[-1])


# ---------------------------------------------------------------- sandbox sections


def zygote(repeats: int) -> None:
    from autograder.sandbox import Limits, Worker, Zygotes

    with Zygotes() as zygotes:
        for name, preload in (("tables", TABLES), ("torch", TORCH)):

            def forked():
                with Worker(Limits(), zygotes=zygotes, preload=preload, name="bench") as worker:
                    return wall(lambda: worker.start(["pass"]))

            forked()  # the zygote's own start and imports are paid once per command, not per worker
            imports = "; ".join(f"import {module}" for module in preload)
            times = interleaved(
                heavy(repeats),
                **{
                    f"worker forked by the zygote ({name})": forked,
                    f"fresh interpreter importing them ({name})": lambda: fresh(imports),
                },
            )
            show(f"zygote: a new worker with the {name} preload {preload}", times, unit=1e-3, unit_name="ms")


def _function_worker(zygotes, cpu):
    from autograder.sandbox import Limits, Worker

    worker = Worker(Limits(), zygotes=zygotes, preload=(), name=f"bench{cpu}", cpu=cpu)
    worker.start(["def f(x):\n    return x"])
    return worker


CALL = {"op": "function", "name": "f", "args": [1], "kwargs": {}}


def _round_trips(worker, count: int, batched: bool = False) -> float:
    began = time.perf_counter()
    for _ in range(count):
        if batched:
            worker.request({"op": "batch", "ops": [CALL, CALL]}, timeout=10)
        else:
            worker.request(CALL, timeout=10)
    return time.perf_counter() - began


FORKED_COLLECTION = """
import gc, os, sys, time
{imports}
if {freeze}:
    gc.collect()
    gc.freeze()
read, write = os.pipe()
if os.fork() == 0:
    began = time.perf_counter()
    gc.collect()
    os.write(write, repr(time.perf_counter() - began).encode())
    os._exit(0)
os.wait()
print(os.read(read, 64).decode())
"""


def freeze(repeats: int) -> None:
    """A full collection in a process forked from one that imported torch, with the
    parent's objects frozen (as the zygote does) and without."""

    def collection(frozen: bool) -> float:
        code = FORKED_COLLECTION.format(imports="; ".join(f"import {m}" for m in TORCH), freeze=frozen)
        out = subprocess.run([PYTHON, "-I", "-B", "-c", code], check=True, env=QUIET, capture_output=True, text=True)
        return float(out.stdout.split()[-1])

    times = interleaved(
        heavy(repeats),
        **{"zygote's objects frozen": lambda: collection(True), "not frozen": lambda: collection(False)},
    )
    show(f"freeze: gc.collect() in a worker forked after importing {TORCH}", times, unit=1e-3, unit_name="ms")


def pipe_reads(repeats: int, count: int = 20_000) -> None:
    """A short reply read off a pipe with a buffer of what a pipe holds (exchange.READ_BYTES)
    against one of 1 MiB, past the allocator's mmap threshold."""
    from autograder.sandbox.exchange import READ_BYTES

    read, write = os.pipe()

    def reads(size: int) -> float:
        began = time.perf_counter()
        for _ in range(count):
            os.write(write, b'{"id":1,"ok":null}\n')
            os.read(read, size)
        return time.perf_counter() - began

    try:
        times = interleaved(
            repeats, **{f"read({READ_BYTES})": lambda: reads(READ_BYTES), "read(1 MiB)": lambda: reads(1 << 20)}
        )
    finally:
        os.close(read)
        os.close(write)
    show(
        f"pipe_reads: a write and a read of a reply line (median of {repeats} x {count})",
        times,
        unit=count * 1e-6,
        unit_name="us",
    )


def cpus(repeats: int, count: int = 2000) -> None:
    from autograder.sandbox import Zygotes

    mine = sorted(os.sched_getaffinity(0))
    if len(mine) < 2:
        print("\ncpus: this process may use one CPU only; nothing to compare")
        return
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {mine[0]})
    try:
        with Zygotes() as zygotes:
            same, other = _function_worker(zygotes, mine[0]), _function_worker(zygotes, mine[1])
            try:
                times = interleaved(
                    repeats,
                    **{
                        "worker on the grader's CPU": lambda: _round_trips(same, count),
                        "worker on the other CPU": lambda: _round_trips(other, count),
                    },
                )
            finally:
                same.close()
                other.close()
    finally:
        os.sched_setaffinity(0, before)
    show(f"cpus: one round trip (median of {repeats} x {count})", times, unit=count * 1e-6, unit_name="us")


def batching(repeats: int, steps: int = 2000) -> None:
    from autograder.sandbox import Zygotes

    mine = sorted(os.sched_getaffinity(0))
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {mine[0]})
    try:
        with Zygotes() as zygotes:
            worker = _function_worker(zygotes, mine[0])
            try:
                times = interleaved(
                    repeats,
                    **{
                        "feedback and get_action, two round trips": lambda: _round_trips(worker, 2 * steps),
                        "feedback with the next get_action, one batch": lambda: _round_trips(worker, steps, True),
                    },
                )
            finally:
                worker.close()
    finally:
        os.sched_setaffinity(0, before)
    show(f"batching: one step of a rollout (median of {repeats} x {steps})", times, unit=steps * 1e-6, unit_name="us")


def side_by_side(repeats: int, trials: int = 300) -> None:
    """ps3's learning runs (the solution's Reinforce, in its worker) in its two towns, one
    after the other against side by side."""
    from autograder.hidden import ps3_learning
    from autograder.hidden.common import simulate_remote_runs
    from autograder.hidden.side_by_side import RemoteRun
    from autograder.kit import AssignmentKit
    from autograder.sandbox import Limits, Worker, Zygotes
    from autograder.session import WorkerSession

    class Counting(WorkerSession):
        requests = 0

        def _request(self, op):
            self.requests += 1
            return super()._request(op)

    mine = sorted(os.sched_getaffinity(0))
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {mine[0]})
    try:
        with Zygotes() as zygotes:
            kit = AssignmentKit.load("ps3_policy_gradient")
            worker = Worker(Limits(), zygotes=zygotes, preload=kit.preload, name="bench", cpu=mine[0])
            worker.start(kit.reference_program.cells)
            session = Counting(worker)
            session.budget = float(10**6)
            round_trips = {}

            def runs():
                made = [ps3_learning.learning_run(session, town, 1, 2) for town in ps3_learning.TOWNS]
                return [RemoteRun(run.agent, run.town, trials, 2, run.what) for run in made]

            def timed(name, together):
                made, requests = runs(), session.requests
                began = time.perf_counter()
                if together:
                    simulate_remote_runs(made)
                else:
                    for run in made:
                        simulate_remote_runs([run])
                seconds = time.perf_counter() - began
                round_trips[name] = session.requests - requests
                return seconds

            times = interleaved(
                repeats,
                **{
                    "the two towns' runs one after the other": lambda: timed("alone", False),
                    "the two towns' runs side by side": lambda: timed("side", True),
                },
            )
            worker.close()
    finally:
        os.sched_setaffinity(0, before)
    show(f"side by side: ps3's learning runs, {trials} trials in each town (median of {repeats})", times)
    print(f"  round trips: {round_trips['alone']} one after the other, {round_trips['side']} side by side")


# ---------------------------------------------------------------- the grader's own work


def _grader_work(rounds: int = 300) -> None:
    """What a grading process computes between round trips: requests encoded, replies decoded."""
    from sandbox_worker import wire

    value = {"states": list(range(200)), "q": [[0.5 * i, -1.25, 3.0] for i in range(100)], "name": "get_action"}
    for _ in range(rounds):
        wire.loads(wire.dumps(value))


def processes(repeats: int) -> None:
    if len(os.sched_getaffinity(0)) < 2:
        print("\nprocesses: this process may use one CPU only; nothing to compare")
        return
    busy = {"two copies on two threads": [], "two copies on two processes": []}

    def on_threads():
        threads = [threading.Thread(target=_grader_work) for _ in range(2)]
        cpu, began = time.process_time(), time.perf_counter()
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        seconds = time.perf_counter() - began
        busy["two copies on two threads"].append((time.process_time() - cpu) / seconds)
        return seconds

    def on_processes():
        children, before, began = [], os.times(), time.perf_counter()
        for _ in range(2):
            pid = os.fork()
            if pid == 0:
                _grader_work()
                os._exit(0)
            children.append(pid)
        for pid in children:
            os.waitpid(pid, 0)
        seconds, after = time.perf_counter() - began, os.times()
        used = after.children_user + after.children_system - before.children_user - before.children_system
        busy["two copies on two processes"].append(used / seconds)
        return seconds

    _grader_work(10)  # imports
    times = interleaved(
        repeats,
        **{
            "one copy of the work alone": lambda: wall(_grader_work),
            "two copies on two threads": on_threads,
            "two copies on two processes": on_processes,
        },
    )
    show("processes: the grader's work twice over (wall time)", times)
    for name, shares in busy.items():
        print(f"  CPUs busy at once, {name}: {median(shares):.2f} (CPU seconds per second)")


# ---------------------------------------------------------------- notebook handling

LOAD_UTILS_ALONE = """
import importlib.util
from pathlib import Path
package = importlib.util.find_spec("nbgrader")
spec = importlib.util.spec_from_file_location("_nbgrader_utils", Path(package.origin).with_name("utils.py"))
module = importlib.util.module_from_spec(spec)
spec.loader.exec_module(module)
"""
KEEP_OUT_RFC = 'import sys\nsys.modules.setdefault("rfc3987_syntax", None)'


def nbgrader(repeats: int) -> None:
    times = interleaved(
        heavy(repeats),
        **{
            "import nbgrader.utils": lambda: timed_inside("import nbgrader.utils", KEEP_OUT_RFC),
            "its utils.py loaded on its own": lambda: timed_inside(LOAD_UTILS_ALONE, KEEP_OUT_RFC),
        },
    )
    show("nbgrader: the cell predicates, imported in a fresh interpreter", times)


def _course_cells() -> list[str]:
    import nbformat

    cells = []
    for folder in ("solutions", "exercises"):
        for path in sorted((REPO_ROOT / folder).glob("*/*.ipynb")):
            cells += [cell.source for cell in nbformat.read(path, as_version=4).cells if cell.cell_type == "code"]
    return cells


def _cpu(function, inner: int = 1) -> float:
    began = time.process_time()
    for _ in range(inner):
        function()
    return (time.process_time() - began) / inner


def ipython(repeats: int) -> None:
    from test_ipython_syntax import magic_lines_in_brackets

    from autograder.ipython_syntax import strip_ipython

    cells = _course_cells()
    small, large = magic_lines_in_brackets(5000), magic_lines_in_brackets(20000)
    times = interleaved(
        repeats,
        **{
            f"a course cell (mean of {len(cells)})": lambda: (
                _cpu(lambda: [strip_ipython(c) for c in cells]) / len(cells)
            ),
            "worst case, 5,000 lines, per line": lambda: _cpu(lambda: strip_ipython(small)) / 5000,
            "worst case, 20,000 lines, per line": lambda: _cpu(lambda: strip_ipython(large)) / 20000,
        },
    )
    medians = show("ipython: stripping IPython syntax (CPU time)", times, unit=1e-6, unit_name="us")
    per_mib = medians["worst case, 20,000 lines, per line"] * 20000 / (len(large) / 2**20)
    print(f"  worst case: {per_mib:.2f} s per MiB of magic-looking lines in brackets")
    try:
        from IPython.core.inputtransformer2 import TransformerManager
    except ImportError:
        print("  (IPython is not installed: its transformer is not compared)")
        return
    manager = TransformerManager()
    magics = {n: "".join(f"%magic{i}\n" for i in range(n)) for n in (100, 200)}
    times = interleaved(
        repeats,
        **{
            "this module, 100 magic lines": lambda: _cpu(lambda: strip_ipython(magics[100])),
            "this module, 200 magic lines": lambda: _cpu(lambda: strip_ipython(magics[200])),
            "IPython's transformer, 100 magic lines": lambda: _cpu(lambda: manager.transform_cell(magics[100])),
            "IPython's transformer, 200 magic lines": lambda: _cpu(lambda: manager.transform_cell(magics[200])),
        },
    )
    show("ipython: a cell of real line magics (CPU time)", times, unit=1e-3, unit_name="ms")


# ---------------------------------------------------------------- the decoder


def decoding(repeats: int, count: int = 80_000) -> None:
    import json

    from sandbox_worker import values, wire

    modulus, group = sys.hash_info.modulus, values.MAX_SHARED_HASH
    plain = json.dumps({"$set": list(range(count))}).encode()
    grouped = json.dumps({"$set": [(i // group) + (i % group) * modulus for i in range(count)]}).encode()
    one_hash = {n: [i * modulus for i in range(1, n + 1)] for n in (2000, 4000)}
    refused = json.dumps({"$set": one_hash[4000]}).encode()

    def refusal():
        try:
            wire.loads(refused)
        except wire.ProtocolError:
            pass

    times = interleaved(
        repeats,
        **{
            f"{count:,} distinct keys": lambda: _cpu(lambda: wire.loads(plain)),
            f"{count:,} keys, {group} per hash value (the cap)": lambda: _cpu(lambda: wire.loads(grouped)),
            "4,000 keys of one hash: refused": lambda: _cpu(refusal),
            "2,000 keys of one hash, set() without a cap": lambda: _cpu(lambda: set(one_hash[2000])),
            "4,000 keys of one hash, set() without a cap": lambda: _cpu(lambda: set(one_hash[4000])),
        },
    )
    show("decoding: a $set (CPU time)", times, unit=1e-3, unit_name="ms")


# ---------------------------------------------------------------- the gradebook


def _toy_source(folder: Path) -> Path:
    import nbformat
    from nbformat.v4 import new_code_cell, new_notebook

    def cell(source, grade_id, **flags):
        made = new_code_cell(source)
        made.metadata["nbgrader"] = {
            "grade": False,
            "solution": False,
            "locked": False,
            "grade_id": grade_id,
            "schema_version": 3,
            **flags,
        }
        return made

    notebook = new_notebook(
        cells=[
            cell("import math", "given", locked=True),
            cell("def f(x):\n    ### BEGIN SOLUTION\n    return x\n    ### END SOLUTION", "answer", solution=True),
            *[cell(f"assert f({i}) == {i}", f"q{i}", grade=True, locked=True, points=1) for i in range(1, 6)],
        ]
    )
    notebook.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    path = folder / "toy.ipynb"
    nbformat.write(notebook, path)
    return path


def recorder(repeats: int, students: int = 20) -> None:
    from autograder import gradebook
    from autograder.results import PartResult, StudentResult

    with tempfile.TemporaryDirectory() as folder:
        source = _toy_source(Path(folder))
        db = gradebook.db_url(Path(folder) / "course")
        gradebook.ensure_assignment("toy", "toy", source, db)
        parts = {f"q{i}": PartResult(f"q{i}", 1.0, 1.0, "passed") for i in range(1, 6)}
        batch = iter(range(10**6))

        def results():
            number = next(batch)
            return [StudentResult(f"s{number}-{i}", parts=dict(parts)) for i in range(students)]

        def one_recorder():
            todo = results()

            def run():
                with gradebook.Recorder(db, assignment="toy", notebook="toy", source=source) as rec:
                    for result in todo:
                        rec.record(result)

            return wall(run)

        def connection_each():
            todo = results()
            return wall(
                lambda: [gradebook.record(r, assignment="toy", notebook="toy", source=source, db_url=db) for r in todo]
            )

        times = interleaved(
            repeats, **{"a connection for each student": connection_each, "one Recorder for them all": one_recorder}
        )
    show(f"recorder: one student of {students} into nbgrader's gradebook", times, unit=students * 1e-3, unit_name="ms")


def report(repeats: int, students: int = 300) -> None:
    import json

    from autograder import reports
    from autograder.results import PartResult, StudentResult

    parts = {
        f"q{i}": PartResult(f"q{i}", 0.0, 2.0, "failed", "the action frequencies differ " * 4) for i in range(1, 6)
    }
    document = {
        "assignment": "ps1_mdp_review",
        "students": {
            f"student{i:04}": reports.student_entry(StudentResult(f"student{i:04}", parts=parts))
            for i in range(students)
        },
    }
    times = interleaved(
        repeats,
        **{
            "one student per line (reports.dumps)": lambda: _cpu(lambda: reports.dumps(document), 10),
            "json.dumps(indent=2)": lambda: _cpu(lambda: json.dumps(document, indent=2), 10),
        },
    )
    show(f"report: the report file of a class of {students}, written once (CPU time)", times, unit=1e-3, unit_name="ms")


# ---------------------------------------------------------------- the command's start-up

TEARDOWN = "import torch, nbgrader.api, nbformat, numpy\n"


def startup(repeats: int) -> None:
    import importlib.util

    if importlib.util.find_spec("rfc3987_syntax") is None:
        print("\nstartup: rfc3987_syntax is not installed here; the sys.modules entry skips nothing")
    else:
        times = interleaved(
            heavy(repeats),
            **{
                "import nbformat": lambda: timed_inside("import nbformat"),
                "import nbformat, rfc3987_syntax kept out": lambda: timed_inside("import nbformat", KEEP_OUT_RFC),
            },
        )
        show("startup: nbformat (and jsonschema) imported in a fresh interpreter", times)
    times = interleaved(
        heavy(repeats),
        **{
            "torch and nbgrader, interpreter's tear-down": lambda: fresh(KEEP_OUT_RFC + "\n" + TEARDOWN),
            "torch and nbgrader, os._exit": lambda: fresh(KEEP_OUT_RFC + "\n" + TEARDOWN + "import os; os._exit(0)"),
        },
    )
    show("startup: a whole interpreter that imported torch and nbgrader", times)
    light = "from autograder import bounds, config, export, feedback, reports, results, sandbox, submissions"
    times = interleaved(
        heavy(repeats),
        **{
            "the command's own imports (light modules)": lambda: timed_inside(light, KEEP_OUT_RFC),
            "autograder.grader (ps1's kit: no torch yet)": lambda: timed_inside(
                "import autograder.grader", KEEP_OUT_RFC
            ),
            "autograder.gradebook (nbgrader)": lambda: timed_inside("import autograder.gradebook", KEEP_OUT_RFC),
        },
    )
    show("startup: imports in a fresh interpreter", times)


def setup(repeats: int) -> None:
    """The reference's cells against the same cells run as a student's program, for each
    assignment, and the setup limit derived from the reference's (grader.py, limits.py)."""
    from autograder import config
    from autograder.kit import AssignmentKit
    from autograder.notebook import build_program
    from autograder.sandbox import Limits, Worker, Zygotes, student_setup_seconds

    print("\nsetup: seconds to run the cells of a program, in a worker started ahead")
    with Zygotes() as zygotes:
        for assignment in config.ASSIGNMENTS:
            kit = AssignmentKit.load(assignment)
            student = build_program(kit.assignment, config.source_notebook(assignment))

            def run(program):
                with Worker(Limits(), zygotes=zygotes, preload=kit.preload) as worker:
                    worker.launch()
                    return worker.start(program.cells).program_seconds

            times = interleaved(repeats, reference=lambda: run(kit.reference_program), student=lambda: run(student))
            show(f"  {assignment}", times)
            limit = student_setup_seconds(median(times["reference"]), Limits())
            print(f"    derived limit {limit:g} s ({limit / Limits().setup_seconds:.2f} of the fixed 120 s before)")


SECTIONS = {
    "zygote": zygote,
    "freeze": freeze,
    "pipe_reads": pipe_reads,
    "cpus": cpus,
    "batching": batching,
    "side_by_side": side_by_side,
    "processes": processes,
    "nbgrader": nbgrader,
    "ipython": ipython,
    "decoding": decoding,
    "recorder": recorder,
    "report": report,
    "startup": startup,
    "setup": setup,
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="measurements of each way, taken in turn")
    parser.add_argument("--only", nargs="+", choices=list(SECTIONS), help="run these sections only")
    args = parser.parse_args()
    print(
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {len(os.sched_getaffinity(0))} CPUs, "
        f"Python {sys.version.split()[0]}, as uid {os.geteuid()}, load average {os.getloadavg()[0]:.1f}; "
        f"medians of {args.repeats}, ratio to the first"
    )
    began = time.perf_counter()
    for name in args.only or SECTIONS:
        SECTIONS[name](args.repeats)
    print(f"\n{time.perf_counter() - began:.0f} s in all")
    return 0


if __name__ == "__main__":
    sys.exit(main())
