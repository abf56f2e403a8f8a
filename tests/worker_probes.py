"""Probes that tests run inside a worker: student code asking what it can read or list.

Each is source code for a worker's cells (it needs `os` imported before it); a probe
answers with plain data: "read", or the name of the OSError that stopped it.
"""

FILE_PROBES = """
def try_read(path):
    try:
        with open(path, "rb") as file:
            file.read(1)
        return "read"
    except OSError as error:
        return type(error).__name__


def listing(path):
    try:
        return sorted(os.listdir(path))
    except OSError as error:
        return type(error).__name__
"""
