"""The init of a worker's pid namespace: reap every process, record how the worker ended, then exit."""

import os

from . import wire


def supervise(worker_pid: int, fds: dict) -> None:
    """Stay behind as init until the worker `worker_pid` ends, write its exit record on
    fds["status"] (`wire.write_exit_record`), and exit. Never returns.

    The worker is not pid 1, so signals reach it as usual (a pid-1 process ignores
    SIGXCPU, for one). Exiting here makes the kernel kill whatever the student left.
    """
    os.close(fds["requests"])
    os.close(fds["replies"])
    while True:
        try:
            pid, status, usage = os.wait4(-1, 0)
        except ChildProcessError:
            os._exit(0)
        if pid == worker_pid:
            break
    try:
        wire.write_exit_record(fds["status"], status, usage)
    finally:
        os._exit(0)
