"""The worker's entry point: `python -I -B -m sandbox_worker --zygote SETTINGS_JSON`, or `--probe`.

The grader starts the zygote (`zygote.py`) once per command; it imports the assignment's
libraries and forks one process per worker. What a forked worker does, in order:

1. join its control groups, die with the zygote, leave the grader's session, enter new
   mount, IPC, network and pid namespaces (`namespaces.py`);
2. isolate: build a root from nothing, holding only the grader's allowlist read-only
   and a fresh /tmp, /dev/shm and /proc, and pivot into it (`filesystem.py`);
3. fork: the parent stays behind as init and writes the worker's exit record
   (`init.py`);
4. confine the child: limits, no_new_privs, its CPU, seccomp, an unprivileged uid
   (`confinement.py`, `seccomp.py`);
5. preload the libraries, cap what Python prints, say hello, run the program and answer
   requests until told to stop or the grader is gone (`server.py`, `operations.py`).

`--probe` only tries step 1's namespaces and exits non-zero with the reason if they are
refused. An error in the worker's own code exits with `wire.WORKER_CRASHED`.
"""

import json
import os
import sys
import traceback

from . import namespaces, wire, zygote

USAGE = "usage: python -m sandbox_worker --zygote SETTINGS_JSON | --probe (the grader starts it)"


def main(argv) -> str | None:
    """Run the command `argv` asks for; the reason it failed, or None."""
    if argv[1:] == ["--probe"]:
        return namespaces.probe()
    if argv[1:2] == ["--zygote"] and len(argv) == 3:
        zygote.serve_zygote(json.loads(argv[2]))
    return USAGE


if __name__ == "__main__":
    try:
        problem = main(sys.argv)
    except BaseException:
        traceback.print_exc()
        os._exit(wire.WORKER_CRASHED)
    sys.exit(problem)
