"""The gradebook's database: its URL, connections with a busy timeout, creation, one writer per database.

Every call opens its own connection and closes it. Writes in one process take a lock per
database, so they never race SQLite's single writer; other processes (formgrader, a
second grader) are waited for with SQLite's busy timeout.
"""

from __future__ import annotations

import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from alembic.script import ScriptDirectory
from nbgrader.api import Base, Gradebook
from nbgrader.dbutil import ALEMBIC_DIR
from sqlalchemy import create_engine, inspect, text
from sqlalchemy.engine import make_url

#: Seconds to wait for another process's write lock before giving up.
SQLITE_BUSY_TIMEOUT = 30.0


def db_url(course_dir: Path) -> str:
    """The gradebook of `course_dir` as nbgrader names it: sqlite:///<absolute path>/gradebook.db."""
    return f"sqlite:///{(Path(course_dir) / 'gradebook.db').resolve()}"


_locks: dict[str, threading.RLock] = {}
_locks_guard = threading.Lock()


@contextmanager
def writing(db_url: str) -> Iterator[None]:
    """Hold this process's write lock of `db_url`: SQLite has one writer at a time, and
    threads that queue here never see 'database is locked'. Reentrant, so `record` can
    call `ensure_assignment`."""
    with _locks_guard:
        lock = _locks.setdefault(db_url, threading.RLock())
    with lock:
        yield


@contextmanager
def opened(db_url: str, course_id: str) -> Iterator[Gradebook]:
    """A gradebook on a connection of its own, closed afterwards."""
    gb = connect(db_url, course_id)
    try:
        yield gb
    finally:
        gb.close()


def connect(db_url: str, course_id: str) -> Gradebook:
    """A gradebook on a connection of its own (created if missing); the caller closes it."""
    path = sqlite_path(db_url)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
    _create_if_missing(db_url)
    return Gradebook(with_busy_timeout(db_url), course_id=course_id)


def _create_if_missing(db_url: str) -> None:
    """Create an empty gradebook the way nbgrader's Gradebook() does (its tables, and
    the alembic revision that `nbgrader db upgrade` starts from), unless it exists.

    Gradebook() would do it too, but it asks for the revision by running the `alembic`
    command, which is only on PATH when the virtualenv is activated; alembic's own
    Python API gives the same revision without running anything.
    """
    path = sqlite_path(db_url)
    if path is not None and path.exists() and path.stat().st_size > 0:
        return
    engine = create_engine(with_busy_timeout(db_url))
    try:
        with engine.begin() as connection:
            if inspect(connection).get_table_names():
                return
            Base.metadata.create_all(connection)
            connection.execute(text("CREATE TABLE alembic_version (version_num VARCHAR(32) NOT NULL)"))
            connection.execute(
                text("INSERT INTO alembic_version (version_num) VALUES (:head)"),
                {"head": ScriptDirectory(ALEMBIC_DIR).get_current_head()},
            )
    finally:
        engine.dispose()


def with_busy_timeout(db_url: str) -> str:
    """`db_url` with SQLite's busy timeout set (unless it sets one), so that a write
    waits for formgrader or another grader instead of failing at once."""
    url = make_url(db_url)
    if url.get_backend_name() != "sqlite" or "timeout" in url.query:
        return db_url
    return url.update_query_dict({"timeout": str(SQLITE_BUSY_TIMEOUT)}).render_as_string(hide_password=False)


def sqlite_path(db_url: str) -> Path | None:
    """The file of a file-backed SQLite URL, else None."""
    url = make_url(db_url)
    if url.get_backend_name() != "sqlite" or not url.database or url.database == ":memory:":
        return None
    return Path(url.database)
