"""The unprivileged uids of the workers: each handed out to one worker at a time, across every grader process."""

from __future__ import annotations

import os
import pwd
import socket
import threading

from ..errors import SandboxError

UID_RANGE = range(61000, 62000)
# Each uid handed out is claimed by a Unix socket bound to an abstract name of its own
# (UID_CLAIM): no other process, another grading process or another grader, can bind
# that name while the socket is open, and the kernel frees it when this process ends.
# A uid is claimed before any process runs as it, so a search of the running processes
# alone would miss it.
UID_CLAIM = "\0autograder-worker-uid-{uid}"


class Uids:
    """Hands out uids of `uids` (a range) that no live worker of any grader process and no account uses.

    One object per process, shared by its workers (the `Zygotes` object holds it); its
    claims end with the process, or with `release`.
    """

    def __init__(self, uids: range = UID_RANGE):
        self.range = uids
        self._claims: dict[int, socket.socket] = {}
        self._lock = threading.Lock()

    def allocate(self) -> int:
        """An unprivileged uid that no live worker (of any grader process) and no account uses."""
        with self._lock:
            busy = running_uids() | set(self._claims)
            start = os.getpid() * 7 % len(self.range)  # different grader processes start apart
            for offset in range(len(self.range)):
                uid = self.range[(start + offset) % len(self.range)]
                if uid not in busy and not account_exists(uid):
                    claim = _claim(uid)
                    if claim is not None:
                        self._claims[uid] = claim
                        return uid
        raise SandboxError(f"every uid in {self.range.start}-{self.range.stop - 1} is in use")

    def release(self, uid: int) -> None:
        """Give `uid` back: another worker, of this process or another one, may take it."""
        with self._lock:
            claim = self._claims.pop(uid, None)
        if claim is not None:
            claim.close()


def _claim(uid: int) -> socket.socket | None:
    """The socket that claims `uid` for this process, or None if another process holds it."""
    claim = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        claim.bind(UID_CLAIM.format(uid=uid))
    except OSError:
        claim.close()
        return None
    return claim


def account_exists(uid: int) -> bool:
    """Whether an account of the machine has the uid `uid`."""
    try:
        pwd.getpwuid(uid)
        return True
    except KeyError:
        return False


def running_uids() -> set[int]:
    """The real uids of every process on the machine."""
    uids = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/status") as status:
                    uids.update(int(line.split()[1]) for line in status if line.startswith("Uid:"))
            except (OSError, IndexError, ValueError):
                pass  # the process ended meanwhile
    return uids
