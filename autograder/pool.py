"""Grading several submissions at once: `--workers N` runs N grading processes.

Processes, not threads: a hidden test runs in the grader (the environment of every
rollout, the comparisons, the encoding of every request), and grading threads would take
turns on one interpreter lock (autograder/DESIGN.md, "Processes, not threads"). Each
grading process has its own interpreter and its own CPU, shared with the workers it
talks to (see `Grader`'s `cpu`).

Each process takes the next submission not yet taken itself (a counter they share), so
the processes keep grading while the parent is busy elsewhere: importing nbgrader,
writing the gradebook. It sends back each `StudentResult`; only the parent writes
anything (gradebook, feedback, report), so a result is recorded once it has arrived,
and an interrupt loses none of those.

    with GradingPool(kit, 2, zygotes=zygotes, seed=0, protected_paths=paths) as pool:
        for submission, result in pool.grade(submissions):
            ...

The processes are forked from the parent (the assignment kit, with its hidden tests and
the reference's program, is loaded once, before), and run only the grader's own code: the
students' code runs in their sandboxed workers, forked by the zygote that the parent
started for them all with `Zygotes.start_ahead`, each process on a socket of its own
(without one started ahead, each process starts its own zygote). A process that
is told to stop (the parent's interrupt, its exit, or its end, however it comes) first
closes its workers, so none is left behind.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import traceback
from multiprocessing.connection import Connection, wait
from typing import Iterable, Iterator

from .errors import GraderError
from .grader import Grader
from .kit import AssignmentKit
from .results import StudentResult, ungraded
from .sandbox import Zygotes
from .sandbox.zygotes import wait_for

# How long a grading process may take to close its workers once told to stop.
STOP_SECONDS = 15.0

PR_SET_PDEATHSIG = 1  # prctl(2): the signal this process gets when its parent ends


class _Stopped(BaseException):
    """Raised in a grading process by SIGTERM: the parent wants it gone."""


def _raise_stopped(signum, frame):
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # once: the clean-up that follows is not cut short
    raise _Stopped()


def _taken(next_position, count: int) -> Iterator[int]:
    """The positions in a batch of `count` that this process takes, one at a time, from
    the `next_position` that every process of the pool shares."""
    while True:
        with next_position.get_lock():
            position = next_position.value
            if position >= count:
                return
            next_position.value = position + 1
        yield position


def _end_with_parent(parent_ends: list[Connection]) -> None:
    """Make this grading process end (by SIGTERM, so its workers are closed first) when
    the command that forked it does, however it ends: killed outright, say.

    The fork copied the command's own ends of the pipes; with them open here, a process
    waiting for its next batch would never see the command gone.
    """
    for end in parent_ends:
        end.close()
    if ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG)")
    if os.getppid() != multiprocessing.parent_process().pid:  # it ended before the line above
        os.kill(os.getpid(), signal.SIGTERM)


def _serve(
    connection: Connection,
    index: int,
    kit: AssignmentKit,
    cpu: int,
    next_position,
    options: dict,
    parent_ends: list[Connection],
    zygotes: Zygotes,
) -> None:
    """A grading process: for each batch of (student_id, notebook) received, grade the
    submissions it takes (see `_taken`) and send back their results.

    Sent back, for each one taken: ("started", position), then ("result", position,
    StudentResult); ("done",) once none is left to take. Or, once, ("grader_error",
    message), after which the process ends. An interrupt is the parent's to handle (it
    tells the process to stop). `zygotes` is this process's copy of the parent's.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    zygotes.adopt(index)  # if the parent started one ahead for the processes
    grader = None
    try:
        signal.signal(signal.SIGTERM, _raise_stopped)
        _end_with_parent(parent_ends)
        grader = Grader(kit, zygotes=zygotes, cpu=cpu, **options)
        grader.warm_up()
        while (batch := connection.recv()) is not None:
            for position in _taken(next_position, len(batch)):
                connection.send(("started", position))
                student_id, notebook = batch[position]
                _send_result(connection, position, student_id, grader.grade(student_id, notebook))
            connection.send(("done",))
    except (_Stopped, EOFError, BrokenPipeError):  # told to stop, or the parent is gone
        pass
    except GraderError as error:  # the instructor's side: no submission can be scored
        try:
            connection.send(("grader_error", str(error)))
        except (OSError, _Stopped):
            pass
    except BaseException:  # a bug in the grader: the parent says so and stops the run
        try:
            connection.send(("grader_error", f"a grading process failed:\n{traceback.format_exc()}"))
        except (OSError, _Stopped):
            pass
    finally:
        while True:  # a SIGTERM may still arrive here, once (its handler then ignores the next)
            try:
                if grader is not None:
                    grader.stop()
                    grader.close()
                zygotes.close()  # one it started itself is waited for, and its folder removed
                break
            except _Stopped:
                continue
        os._exit(0)  # nothing of the parent's (atexit handlers, buffers) runs twice


def _send_result(connection: Connection, position: int, student_id: str, result: StudentResult) -> None:
    """Send ("result", position, result). A result that cannot be sent (Connection.send
    pickles it whole before it writes anything) is sent as that student's error instead,
    so that the others are still graded."""
    try:
        connection.send(("result", position, result))
    except (_Stopped, OSError):  # told to stop, or the parent is gone: _serve's to handle
        raise
    except Exception as error:
        print(f"warning: the result of {student_id} could not be sent back:\n{traceback.format_exc()}", file=sys.stderr)
        reason = (
            f"the grader could not record this submission's result ({type(error).__name__}); your "
            "instructor can see why"
        )
        points = {grade_id: part.max_score for grade_id, part in result.parts.items()}
        connection.send(("result", position, ungraded(student_id, points, reason)))


class GradingPool:
    """`count` grading processes for one assignment; `options` go to each one's Grader.

    zygotes: the command's zygotes (it owns them): the processes fork their workers from
        the one started ahead for them (`Zygotes.start_ahead`), or each from its own.
    """

    def __init__(self, kit: AssignmentKit, count: int, *, zygotes: Zygotes, **options):
        if count < 1:
            raise ValueError(f"a grading pool needs at least one process, not {count}")
        self.kit = kit
        self.count = count
        self.options = options
        self.zygotes = zygotes
        self._processes: list[multiprocessing.Process] = []
        self._connections: list[Connection] = []
        self._next_position = None  # shared by the processes: the next submission to take
        self._running: set[Connection] = set()  # processes still at work on grade()'s submissions
        self._zygotes: list = []  # started ahead by Zygotes.start_ahead, for these processes

    def __enter__(self) -> GradingPool:
        cpus = sorted(os.sched_getaffinity(0))
        context = multiprocessing.get_context("fork")
        self._next_position = context.Value("q", 0)
        for index in range(self.count):
            ours, theirs = context.Pipe()
            process = context.Process(
                target=_serve,
                args=(
                    theirs,
                    index,
                    self.kit,
                    cpus[index % len(cpus)],
                    self._next_position,
                    self.options,
                    [ours, *self._connections],
                    self.zygotes,
                ),
                name=f"grader-{index + 1}",
                daemon=True,
            )
            process.start()
            theirs.close()
            self._processes.append(process)
            self._connections.append(ours)
        self._zygotes = self.zygotes.release()
        return self

    def __exit__(self, *exc_info) -> None:
        self.stop()

    def grade(self, submissions: Iterable) -> Iterator[tuple[object, object]]:
        """(submission, StudentResult) for each submission, in the order they finish.

        Each submission needs `student_id` and `notebook`. Grading starts in this call,
        and the processes take one submission after another themselves: they grade
        while the caller does other things (imports nbgrader, records a result) before
        it asks for the next result. Iterating raises GraderError when a process reports
        one (or ends without a word); the pool is then of no more use. One grade() at a
        time: iterate it to the end before the next.
        """
        if self._running:
            raise RuntimeError("this pool is still grading the submissions of the last grade() call")
        batch = list(submissions)
        self._next_position.value = 0
        tasks = [(submission.student_id, submission.notebook) for submission in batch]
        for connection in self._connections:
            try:
                connection.send(tasks)
            except OSError:  # the process has ended: its last words (or its end) are read below
                pass
        self._running = set(self._connections)
        return self._results(batch)

    def _results(self, batch: list) -> Iterator[tuple[object, object]]:
        running = self._running
        grading: dict[Connection, object] = {}  # connection -> the submission it grades
        while running:
            for connection in wait(list(running)):
                try:
                    kind, *payload = connection.recv()
                except (EOFError, OSError):
                    submission = grading.get(connection)
                    during = f" while grading {submission.student_id}" if submission is not None else ""
                    raise GraderError(f"a grading process ended{during}") from None
                if kind == "started":
                    grading[connection] = batch[payload[0]]
                elif kind == "result":
                    del grading[connection]
                    position, result = payload
                    yield batch[position], result
                elif kind == "done":
                    running.discard(connection)
                else:  # "grader_error"
                    raise GraderError(payload[0])

    def stop(self) -> None:
        """End every grading process; each closes its workers first. Safe to call twice."""
        for connection, process in zip(self._connections, self._processes):
            if connection in self._running:
                process.terminate()  # interrupted while grading: SIGTERM, caught in _serve
            else:
                try:
                    connection.send(None)  # an idle process ends at once
                except OSError:
                    pass
        for process in self._processes:
            process.join(STOP_SECONDS)
            if process.is_alive():
                process.kill()
                process.join()
        for connection in self._connections:
            connection.close()
        wait_for(self._zygotes)
        self._processes, self._connections, self._running, self._zygotes = [], [], set(), []
