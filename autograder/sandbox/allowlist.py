"""What a worker's file system holds: an allowlist, computed once in the grader.

A worker's root is built from nothing (sandbox_worker.filesystem's `isolate_filesystem`): an empty
tmpfs into which only the paths listed here are bound, read-only and at the same
absolute paths (so sys.path, the virtualenv and an editable install's finder keep
working), before the worker pivots into it. No other path of the machine exists inside:
not the repository, not a second clone of the course, a backup or a class's zip, wherever
they lie. What is bound in:

- the interpreter: its executable, libpython, the standard library, the virtualenv (its
  pyvenv.cfg, its site-packages), each site-packages folder, and the folders of the
  preloaded packages, of `rlcourse` and of `sandbox_worker`, the worker's own code (for an
  editable install, the repository's `rlcourse/` and `sandbox_worker/` alone, never the
  repository);
- the system's share: the programs of /usr/bin, the shared libraries (the multiarch
  folders and the loader's), the loader's cache, locale data, time zones and fonts;
- the devices null, zero, full, random and urandom;
- symbolic links met on the way to those paths (/lib -> usr/lib, /etc/localtime), as links.

Inside a bound folder the grader's own package (a non-editable `pip install .` copies
autograder/, hidden tests included, into site-packages) and any protected path are
covered by empty read-only mounts. The worker adds a fresh /tmp, /dev/shm and /proc.

    root = worker_root(("numpy", "rlcourse"), protected=("/srv/course",))
    root["bind"], root["links"], root["mask"], root["devices"]
"""

from __future__ import annotations

import functools
import json
import os
import struct
import subprocess
import sys
from pathlib import Path

GRADER_PACKAGE = "autograder"
PT_INTERP = 3  # the ELF program header that names the dynamic loader
DEVICES = ("/dev/null", "/dev/zero", "/dev/full", "/dev/random", "/dev/urandom")
# The standard streams and descriptors, as a system's /dev has them (they lead into /proc/self).
DEVICE_LINKS = {
    "/dev/fd": "/proc/self/fd",
    "/dev/stdin": "/proc/self/fd/0",
    "/dev/stdout": "/proc/self/fd/1",
    "/dev/stderr": "/proc/self/fd/2",
}
# Programs (a student's subprocess, ctypes' library search), shared libraries (the
# multiarch folders; the whole of /lib and /usr/lib on a system without them), the
# loader's cache, locale data, time zones, and fonts (matplotlib's font list names
# system fonts, which it opens when it draws text).
SYSTEM_PATHS = (
    "/usr/bin",
    "/bin",
    "/lib64",
    "/usr/lib64",
    "/lib/{multiarch}",
    "/usr/lib/{multiarch}",
    "/usr/lib/locale",
    "/etc/ld.so.cache",
    "/etc/localtime",
    "/usr/share/zoneinfo",
    "/usr/share/fonts",
)

# Run by the worker's own interpreter, as the worker runs (-I): where its parts lie.
PROBE = """
import importlib.util, json, os, site, sys, sysconfig
packages = {}
for name in sys.argv[1:]:
    spec = importlib.util.find_spec(name)
    packages[name] = [] if spec is None else list(spec.submodule_search_locations or [os.path.dirname(spec.origin)])
shared = sysconfig.get_config_var("Py_ENABLE_SHARED")
print(json.dumps({
    "executable": os.path.realpath(sys.executable), "prefix": sys.prefix, "base_prefix": sys.base_prefix,
    "paths": [sysconfig.get_paths()[key] for key in ("stdlib", "platstdlib", "purelib", "platlib")],
    "site": site.getsitepackages(), "sys_path": sys.path, "packages": packages,
    "libpython": os.path.join(sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME"))
                 if shared else None,
    "multiarch": sysconfig.get_config_var("MULTIARCH") or "",
}))
"""


@functools.cache
def interpreter(packages: tuple[str, ...]) -> dict:
    """What the worker's interpreter reports about itself, and where `packages` (top-level
    names) lie for it: asked once per set of packages, of `sys.executable -I`."""
    done = subprocess.run(
        [sys.executable, "-I", "-c", PROBE, *packages], capture_output=True, text=True, timeout=60, cwd="/"
    )
    if done.returncode != 0:
        raise RuntimeError(f"the worker's interpreter could not describe itself: {done.stderr.strip()[-500:]}")
    return json.loads(done.stdout)


WORKER_PACKAGES = ("rlcourse", "sandbox_worker")  # every worker imports these (the second is its own code)


def top_level(preload) -> tuple[str, ...]:
    """The top-level packages of `preload`, and WORKER_PACKAGES, which every worker may import."""
    return tuple(sorted({name.partition(".")[0] for name in (*preload, *WORKER_PACKAGES)}))


def python_paths(preload) -> tuple[str, ...]:
    """The paths the worker's Python needs (not yet resolved): interpreter, libpython,
    standard library, virtualenv, site-packages, the preloaded packages and WORKER_PACKAGES."""
    facts = interpreter(top_level(preload))
    paths = [facts["executable"], facts["libpython"], *facts["paths"], *facts["site"]]
    if facts["prefix"] != facts["base_prefix"]:
        paths.append(facts["prefix"])  # a virtualenv: its pyvenv.cfg tells the interpreter where it is
    for folders in facts["packages"].values():
        paths += folders
    return tuple(path for path in paths if path)


@functools.cache
def worker_root(preload=(), protected=()) -> dict:
    """The plan of a worker's root for a set of preloaded modules and protected paths.

    Returns plain data for the worker's config: "bind", real absolute paths (folders or
    files) none inside another, sorted; "links", [path, target] of the symbolic links to
    make (none inside a bound path, where the bind shows them); "devices", the device
    nodes to bind; "mask", the paths inside bound folders to cover with something empty
    (the grader's package wherever the interpreter could import it, and the protected
    paths that lie there).
    """
    facts = interpreter(top_level(preload))
    system = [os.path.normpath(path.format(multiarch=facts["multiarch"])) for path in SYSTEM_PATHS]
    wanted = [*python_paths(preload), elf_interpreter(facts["executable"]), *system]
    binds, links = resolve(wanted)
    links = {**{link: target for link, target in links.items() if not within_any(link, binds)}, **DEVICE_LINKS}
    devices = [device for device in DEVICES if os.path.exists(device)]
    return {
        "bind": binds,
        "links": sorted(map(list, links.items())),
        "devices": devices,
        "mask": masks(binds, preload, protected),
    }


def masks(binds, preload, protected) -> list[str]:
    """The grader's package in every folder the worker imports from, and each protected
    path, wherever they lie inside a bound path."""
    facts = interpreter(top_level(preload))
    folders = {*facts["sys_path"], *facts["site"], *facts["paths"]}
    candidates = [os.path.join(folder, GRADER_PACKAGE) for folder in folders if folder]
    candidates += [os.path.join(folder, GRADER_PACKAGE + ".py") for folder in folders if folder]
    real = [os.path.realpath(path) for path in [*candidates, *protected] if os.path.lexists(path)]
    return sorted({path for path in real if within_any(path, binds)})


def elf_interpreter(executable: str) -> str | None:
    """The dynamic loader a 64-bit ELF executable names (its PT_INTERP), which every new
    process of it needs (a student's subprocess); None for anything else."""
    with open(executable, "rb") as file:
        header = file.read(64)
        if header[:4] != b"\x7fELF" or header[4] != 2:
            return None
        order = "<" if header[5] == 1 else ">"
        (table,) = struct.unpack_from(order + "Q", header, 32)  # e_phoff: where the program headers lie
        entry_size, entries = struct.unpack_from(order + "HH", header, 54)  # e_phentsize, e_phnum
        for index in range(entries):
            file.seek(table + index * entry_size)
            kind, _, offset, _, _, size = struct.unpack(order + "IIQQQQ", file.read(40))
            if kind == PT_INTERP:
                file.seek(offset)
                return file.read(size).rstrip(b"\0").decode()
    return None


def resolve(wanted) -> tuple[list[str], dict[str, str]]:
    """(the outermost real paths of `wanted` that exist, {symbolic link: target} met on the way)."""
    real, links = set(), {}
    for path in wanted:
        if path and os.path.lexists(path):
            links.update(links_on_the_way(path))
            real.add(os.path.realpath(path))
    return sorted(path for path in real if not any(other != path and inside(path, other) for other in real)), links


def links_on_the_way(path: str, hops: int = 40) -> dict[str, str]:
    """{link: target} for each symbolic link met while resolving the absolute `path`."""
    found = {}
    current, pending = "/", list(Path(path).parts[1:])
    while pending:
        candidate = os.path.join(current, pending.pop(0))
        if os.path.islink(candidate) and len(found) < hops:
            target = os.readlink(candidate)
            found[candidate] = target
            pending = list(Path(os.path.normpath(os.path.join(current, target))).parts[1:]) + pending
            current = "/"
        else:
            current = candidate
    return found


def inside(path: str, folder: str) -> bool:
    """Whether `path` is `folder` or lies below it (both absolute and normalised)."""
    return path == folder or path.startswith(folder.rstrip("/") + "/")


def within_any(path: str, folders) -> bool:
    return any(inside(path, folder) for folder in folders)


def etc_files(uid: int | None, home: str) -> dict[str, str]:
    """A minimal /etc/passwd and /etc/group: root, the worker's own uid (as "student", at
    home in its working folder) and nobody; no account of the machine is named."""
    users = [("root", 0, "/root"), ("nobody", 65534, "/nonexistent")]
    if uid not in (None, 0, 65534):
        users.insert(1, ("student", uid, home))
    return {
        "/etc/passwd": "".join(
            f"{name}:x:{number}:{number}:{name}:{folder}:/usr/sbin/nologin\n" for name, number, folder in users
        ),
        "/etc/group": "".join(f"{name}:x:{number}:\n" for name, number, _ in users),
    }


def describe_root(hello: dict) -> str:
    """The file-system part of the isolation line: what was bound in, what the protected
    paths show (nothing, or only the bound paths inside them), what is fresh."""
    text = "root built from nothing; read-only: " + ", ".join(hello.get("bound", []))
    if hello.get("devices"):
        text += "; devices " + ", ".join(hello["devices"])
    if hello.get("masked"):
        text += "; covered: " + ", ".join(hello["masked"])
    if hello.get("hidden"):
        text += "; hidden: " + ", ".join(hello["hidden"])
    if hello.get("kept"):
        text += "; kept visible inside them: " + ", ".join(hello["kept"])
    if hello.get("visible"):
        text += "; VISIBLE although protected: " + ", ".join(hello["visible"])
    text += f"; fresh {', '.join(hello.get('fresh', []))}; {hello.get('readonly_mounts', 0)} mounts read-only"
    if hello.get("readonly_failures"):
        text += f" (not: {', '.join(hello['readonly_failures'])})"
    return text
