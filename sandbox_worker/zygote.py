"""The zygote: imports the assignment's libraries once, then forks a worker for each request it gets.

It runs as the grader's user and runs no student code ever; a new worker is a fork of
it, which has the libraries already. A forked process joins the
worker's control groups, dies with the zygote, leaves the grader's session, enters the
worker's namespaces and runs the worker (`worker.run`).
"""

import errno
import gc
import json
import os
import select
import signal
import socket
import time
import traceback

from . import wire
from .libraries import preload
from .namespaces import die_with_parent, enter_namespaces
from .worker import run


def serve_zygote(settings):
    """Import the libraries, then fork a worker for each request on a control socket.

    There is one control socket per grading process that this zygote serves (settings
    "fds"). A request is one message: {"config": ..., "environment": ...} with four file
    descriptors attached (the worker's ends of the request, reply and status pipes, and
    the write end of its output pipe). The answer, on the same socket, is {"pid": ...}
    with a pidfd attached, by which the grader watches and kills the new process. A
    socket that its grading process closes (or leaves behind, by exiting, even killed
    outright) is closed here, and the workers forked for it are killed and their control
    groups removed: no worker outlives the process that asked for it. The zygote ends
    when no socket is left.
    """
    preload(settings["preload"])
    # What the libraries made lives as long as the workers: out of every worker's collections,
    # which would otherwise walk (and, writing to each object, copy) all of it.
    gc.collect()
    gc.freeze()
    controls = [socket.socket(fileno=fd) for fd in settings["fds"]]
    workers = {}  # pid -> (its control socket, its control group folders), until reaped
    leftovers = []  # control group folders of killed workers, removed once their processes are gone
    while controls:
        for pid in reap():
            workers.pop(pid, None)
        leftovers = remove_groups(leftovers)
        for control in select.select(controls, [], [], 1.0)[0]:
            if not fork_worker(control, controls, workers):  # its grading process is gone
                leftovers += end_workers_of(control, workers)
                control.close()
                controls.remove(control)
    remove_groups(leftovers, seconds=5)
    os._exit(0)


def fork_worker(control, controls, workers) -> bool:
    """Fork the worker that the next message on `control` asks for and answer with its pid
    and a pidfd; record it in `workers`. False when the grading process behind `control`
    is gone (the socket is closed or broken)."""
    try:
        message, fds, _, _ = socket.recv_fds(control, 1 << 22, 4)
    except OSError:
        message, fds = b"", []
    if not message:
        return False
    request = json.loads(message)
    zygote = os.getpid()
    pid = os.fork()
    if pid == 0:
        for each in controls:
            each.close()
        spawned(request, fds, zygote)
    workers[pid] = (control, request["config"].get("cgroup", []))
    for fd in fds:
        os.close(fd)
    pidfd = os.pidfd_open(pid)  # before the next reap(), so the pid cannot be reused yet
    try:
        socket.send_fds(control, [json.dumps({"pid": pid}).encode()], [pidfd])
    except OSError:
        return False
    finally:
        os.close(pidfd)
    return True


def end_workers_of(control, workers):
    """SIGKILL the workers forked for `control` (their inits die with them, and with each
    init its pid namespace); returns their control group folders, to remove once empty.
    A pid in `workers` is not reaped yet, so it still names that worker."""
    folders = []
    for pid, (owner, groups) in list(workers.items()):
        if owner is control:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            workers[pid] = (None, groups)
            folders += groups
    return folders


def remove_groups(folders, seconds=0.0):
    """Remove the control group folders whose processes are gone (trying for up to
    `seconds`); returns those still in use. The grader removes its workers' groups itself;
    this is for the workers of a grading process that ended without doing so."""
    deadline = time.monotonic() + seconds
    while True:
        left = []
        for folder in folders:
            try:
                os.rmdir(folder)
            except OSError as error:
                if error.errno == errno.EBUSY:
                    left.append(folder)  # a process of it is still dying
                # else it is gone already (the grader removed it), or cannot be removed at all
        if not left or time.monotonic() >= deadline:
            return left
        reap()
        folders = left
        time.sleep(0.02)


def reap():
    """Collect the zygote's ended children (the grader watches them through pidfds); their pids."""
    pids = []
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return pids
        if pid == 0:
            return pids
        pids.append(pid)


def spawned(request, fds, zygote):
    """A freshly forked process: become the worker's sandbox, then run it. Never returns.

    Before anything else it joins the worker's control groups (made by the grader) and
    asks to be killed when the zygote dies, so no process of the worker is ever outside
    its limits or outlives the zygote.
    """
    try:
        config = request["config"]
        join_groups(config.get("cgroup", []))
        die_with_parent(pid=zygote)
        requests, replies, status, output = fds
        os.setsid()  # out of the grader's session and process group, like start_new_session
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(output, 1)
        os.dup2(output, 2)
        for fd in (null, output):
            os.close(fd)
        os.environ.clear()
        os.environ.update(request["environment"])
        config["fds"] = {"requests": requests, "replies": replies, "status": status}
        if config["isolate"]:
            enter_namespaces(config["fds"].values())
        run(config)
    except BaseException:
        traceback.print_exc()
    os._exit(wire.WORKER_CRASHED)


def join_groups(folders):
    """Move this process into each control group folder (every process it starts follows)."""
    for folder in folders:
        with open(os.path.join(folder, "cgroup.procs"), "w") as procs:
            procs.write(str(os.getpid()))
