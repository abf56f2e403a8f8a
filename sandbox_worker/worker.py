"""One worker's life once the zygote has forked it: isolate, fork the init, confine, serve."""

import os
import sys

from .confinement import confine
from .filesystem import isolate_filesystem
from .init import supervise
from .libraries import preload
from .server import Server


def run(config) -> None:
    """Isolate (when config["isolate"]), fork the init, confine the worker and serve. Never returns.

    config: the grader's plain-data settings of this worker, with "fds" (the worker's
    ends of the request, reply and status pipes) added by the zygote.
    """
    sys.argv = [""]  # the student sees an ordinary, empty command line
    facts = {"namespaces": False}
    if config["isolate"]:
        facts.update(isolate_filesystem(config))
    worker_pid = os.fork()
    if worker_pid:
        supervise(worker_pid, config["fds"])
    os.close(config["fds"]["status"])
    if not config["isolate"]:
        # Without a mount namespace the interpreter may lie where the unprivileged uid
        # cannot read (under /root, mode 700): import the trusted libraries while still root.
        preload(config["preload"])
    facts.update(confine(config))
    Server(config, facts).serve()
