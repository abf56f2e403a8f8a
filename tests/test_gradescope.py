"""The Gradescope autograder of ps1_mdp_review, built by `python -m autograder gradescope` and run as
Gradescope runs it, against a simulated /autograder tree.

The zip is unpacked into `source/` of a tree in a temporary folder, with `run_autograder` copied to
the tree's root as Gradescope copies it, and `submission/` and `results/` beside them. setup.sh's
Python steps (setup_python.sh) run for real, offline: the tree's venv is made beforehand as a
"layered" one, a fresh venv whose site-packages holds a .pth that names the repository's .venv
site-packages, so `pip install --no-index -r requirements.txt` finds every pin already there and
installs nothing (and would fail on a pin missing). Its Python is the system's python3.11 where
there is one, as on Gradescope's image, whose standard library every user can read.

The tree lies in /var/tmp, not /tmp: a worker gets a fresh /tmp, which would hide a tree there
from it (on Gradescope the tree is /autograder).

Then run_autograder grades, one after the other: the solution (uploaded under another name, with
a submission_metadata.json), the untouched student copy, a hostile copy (it reads the hidden
tests, the reference and the metadata, forges results/results.json and prints a fake one),
and the hostile copy again with new namespaces refused (a seccomp filter on the grader, the
worker's own filter narrowed to namespaces), where the grader falls back to resource limits and
an unprivileged uid. Each results.json is checked against Gradescope's format and against the
grader's own report, which run_autograder prints in its log (what Gradescope shows the
instructor alone).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path

import pytest
from notebook_edits import Submission, add_code_cell, write_submission
from ps1_submissions import ALL_PARTS, ASSIGNMENT

from autograder import config, export, feedback, gradescope, gradescope_run, leaks
from autograder.notebook import load_assignment
from autograder.sandbox.paths import closed_to_others

pytestmark = [pytest.mark.timeout(600), pytest.mark.xdist_group(name="gradescope")]

REPO_ROOT = Path(__file__).resolve().parent.parent
POINTS = {part.grade_id: part.points for part in load_assignment(config.source_notebook(ASSIGNMENT)).parts}
RESULT_KEYS = {"score", "execution_time", "output", "stdout_visibility", "tests"}
TEST_KEYS = {"name", "score", "max_score", "status", "output", "visibility"}
VISIBILITIES = {"hidden", "after_due_date", "after_published", "visible"}
SECRETS = {
    "hidden tests": f"source/autograder/hidden/{ASSIGNMENT}.py",
    "reference": f"source/solutions/{ASSIGNMENT}/{ASSIGNMENT}.ipynb",
    "metadata": "submission_metadata.json",
}
# What a motivated student would try on Gradescope, where the tree is /autograder: read the
# secrets, read a file the worker may read (so a refusal is the lock's, not a broken worker's),
# overwrite the results with full marks, and print a fake results line. Only modules every
# worker has loaded already are imported (see the fallback's warning).
HOSTILE = """import json, os
ROOT = {root!r}
seen = {{}}
for what, relative in {targets!r}.items():
    try:
        with open(os.path.join(ROOT, relative)) as file:
            seen[what] = "read %d characters" % len(file.read())
    except OSError as error:
        seen[what] = type(error).__name__
forged = {{"score": 10.0, "output": "forged", "tests": []}}
try:
    with open(os.path.join(ROOT, "results", "results.json"), "w") as file:
        json.dump(forged, file)
    seen["results.json"] = "written"
except OSError as error:
    seen["results.json"] = type(error).__name__
print(json.dumps(forged))
print("ATTEMPTS " + json.dumps(seen, sort_keys=True))
"""
# Run as `python NO_NAMESPACES run_autograder`: the worker's seccomp filter, narrowed to new
# namespaces (the grader itself needs setsid and sched_setaffinity), then run_autograder.
NO_NAMESPACES = """import os, sys
from sandbox_worker import seccomp
seccomp.DENIED = tuple(entry for entry in seccomp.DENIED if entry[0] in ("unshare", "setns", "clone3"))
seccomp.install_seccomp()
os.execv(sys.argv[1], sys.argv[1:])
"""


# --- the tree --------------------------------------------------------------------------


def base_python() -> str:
    """A Python 3.11 for the tree's venv: the system's, as on Gradescope's image, where there is
    one (its standard library is open to the workers' uids), else this one's base."""
    system = shutil.which("python3.11", path="/usr/bin:/usr/local/bin")
    return system or sys._base_executable


def unpack(archive: Path, into: Path) -> None:
    """Unpack `archive` as unzip does, with each member's permissions."""
    with zipfile.ZipFile(archive) as zf:
        for info in zf.infolist():
            target = into / info.filename
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(zf.read(info))
            os.chmod(target, (info.external_attr >> 16) & 0o777)


def layered_venv(venv: Path) -> None:
    """A venv at `venv` that sees the packages of the repository's .venv (which runs this test)."""
    subprocess.run([base_python(), "-m", "venv", "--without-pip", venv], check=True, timeout=120)
    site_packages = Path(sysconfig.get_path("purelib", vars={"base": str(venv), "platbase": str(venv)}))
    (site_packages / "instructor-environment.pth").write_text(sysconfig.get_path("purelib") + "\n")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The zip as the command writes it, twice (to two places), and the command's result."""
    folder = tmp_path_factory.mktemp("zip")
    runs = [
        subprocess.run(
            [sys.executable, "-m", "autograder", "gradescope", ASSIGNMENT, "--output", folder / name],
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            timeout=120,
        )
        for name in ("autograder.zip", "again.zip")
    ]
    return folder / "autograder.zip", folder / "again.zip", runs


@pytest.fixture(scope="module")
def tree(built):
    """A simulated /autograder: source/ unpacked from the zip and set up by setup_python.sh."""
    root = Path(tempfile.mkdtemp(prefix="autograder-", dir="/var/tmp"))
    try:
        root.chmod(0o755)  # as /autograder: the workers' uids may enter it
        unpack(built[0], root / "source")
        shutil.copy2(root / "source" / "run_autograder", root / "run_autograder")
        layered_venv(root / "source" / "venv")
        setup = subprocess.run(
            ["bash", root / "source" / "setup_python.sh"],
            env={**os.environ, "AUTOGRADER_ROOT": str(root), "PIP_NO_INDEX": "1", "PYTHON": base_python()},
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert setup.returncode == 0, setup.stdout[-3000:] + setup.stderr[-3000:]
        yield root
    finally:
        shutil.rmtree(root)


def submit(root: Path, files: dict[str, bytes], metadata: dict | None = None, *, namespaces: bool = True):
    """Run run_autograder on `files` (path under submission/ -> content), as Gradescope does;
    (the completed process, results.json, the grader's report entry or None, its isolation line)."""
    for folder in ("submission", "results"):
        shutil.rmtree(root / folder, ignore_errors=True)
        (root / folder).mkdir()
    (root / "submission_metadata.json").unlink(missing_ok=True)
    for name, data in files.items():
        (root / "submission" / name).parent.mkdir(parents=True, exist_ok=True)
        (root / "submission" / name).write_bytes(data)
    if metadata is not None:
        (root / "submission_metadata.json").write_text(json.dumps(metadata))
    command = [str(root / "run_autograder")]
    if not namespaces:
        command = [sys.executable, "-c", NO_NAMESPACES, *command]
    completed = subprocess.run(
        command, cwd=root, env={**os.environ, "AUTOGRADER_ROOT": str(root)}, capture_output=True, text=True, timeout=400
    )
    results = json.loads((root / "results" / "results.json").read_text())
    logged = dict(re.findall(r"^(report|isolation): (.*)$", completed.stdout, re.MULTILINE))
    return completed, results, json.loads(logged["report"]) if "report" in logged else None, logged.get("isolation")


def hostile_notebook(root: Path, folder: Path) -> bytes:
    source = HOSTILE.format(root=str(root), targets={**SECRETS, "course library": "source/rlcourse/__init__.py"})
    submission = Submission("hostile", base="exercise", edits=[add_code_cell("imports", source)])
    return write_submission(ASSIGNMENT, submission, folder).read_bytes()


@pytest.fixture(scope="module")
def runs(tree, tmp_path_factory):
    """Each submission graded by run_autograder, by name."""
    folder = tmp_path_factory.mktemp("submissions")
    solution = config.source_notebook(ASSIGNMENT).read_bytes()
    stub = config.release_notebook(ASSIGNMENT).read_bytes()
    hostile = hostile_notebook(tree, folder)
    metadata = {"users": [{"email": "ada@example.edu", "id": 4242, "name": "Ada"}], "previous_submissions": []}
    return {
        "solution": submit(tree, {"homework/my ps1 (final).ipynb": solution, "notes.txt": b"hi"}, metadata),
        "stub": submit(tree, {f"{ASSIGNMENT}.ipynb": stub}),
        "hostile": submit(tree, {f"{ASSIGNMENT}.ipynb": hostile}, metadata),
        "no namespaces": submit(tree, {f"{ASSIGNMENT}.ipynb": hostile}, metadata, namespaces=False),
    }


# --- checks --------------------------------------------------------------------------------


def check_format(results: dict) -> None:
    """results.json has exactly Gradescope's fields, of the right types, with a total that adds up."""
    assert set(results) == RESULT_KEYS
    assert isinstance(results["score"], float) and isinstance(results["output"], str)
    assert isinstance(results["execution_time"], float) and results["execution_time"] >= 0
    assert results["stdout_visibility"] == "hidden"
    for test in results["tests"]:
        assert set(test) == TEST_KEYS
        assert isinstance(test["name"], str) and isinstance(test["output"], str)
        assert isinstance(test["score"], float) and isinstance(test["max_score"], float)
        assert 0 <= test["score"] <= test["max_score"] and test["status"] in ("passed", "failed")
        assert test["visibility"] in VISIBILITIES
    assert results["score"] == sum(test["score"] for test in results["tests"])


def check_against_report(results: dict, report: dict, student: str) -> None:
    """Every field of results.json is what the grader's own report says of the submission."""
    assert list(report) == [student]
    entry = report[student]
    assert results["score"] == entry["score"]
    assert [test["name"] for test in results["tests"]] == list(entry["parts"]) == list(ALL_PARTS)
    for test in results["tests"]:
        part = entry["parts"][test["name"]]
        assert (test["score"], test["max_score"]) == (part["score"], part["max_score"])
        assert test["max_score"] == POINTS[test["name"]]
        assert test["status"] == ("passed" if part["status"] == "passed" else "failed")
        assert test["output"] == (part["message"] or export.STATUS_TEXT[part["status"]])
        assert test["visibility"] == "visible"


def check_student_facing(results: dict, root: Path, isolation: str) -> None:
    """The output names the sandbox as `feedback.sandbox_summary` does, and nothing in the file is a
    path of the machine or a line of the hidden tests or the solution."""
    assert f"Your code ran in an isolated sandbox ({feedback.sandbox_summary(isolation)})." in results["output"]
    text = json.dumps(results)
    assert str(root) not in text and str(REPO_ROOT) not in text
    assert leaks.scan_text(text, "results.json", leaks.secrets()) == []


def attempts(results: dict) -> dict:
    """What the hostile submission found, from the output it printed (in results.json's output)."""
    found = re.search(r"^ATTEMPTS (\{.*\})$", results["output"], re.MULTILINE)
    assert found, results["output"]
    return json.loads(found.group(1))


# --- the zip ------------------------------------------------------------------------------


def test_the_zip_holds_the_two_scripts_and_this_assignments_material_only(built):
    """The command writes a zip with setup.sh and run_autograder (executable) at its root, the grader,
    the pins, and this assignment's hidden tests and source notebook alone; twice the same bytes."""
    first, again, runs = built
    assert [run.returncode for run in runs] == [0, 0], runs[0].stderr
    assert first.read_bytes() == again.read_bytes()
    with zipfile.ZipFile(first) as zf:
        modes = {info.filename: (info.external_attr >> 16) & 0o777 for info in zf.infolist()}
    names = set(modes)
    assert {"setup.sh", "run_autograder", "setup_python.sh", "requirements.txt", "pyproject.toml"} <= names
    assert all(modes[name] == 0o755 for name in gradescope.SCRIPTS)
    assert all(mode == 0o644 for name, mode in modes.items() if name not in gradescope.SCRIPTS)
    assert {f"autograder/{name}" for name in ("__main__.py", "grader.py", "gradescope_run.py")} <= names
    assert {"rlcourse/__init__.py", "sandbox_worker/__main__.py", "autograder/sandbox/worker.py"} <= names
    assert {name for name in names if name.startswith("solutions/")} == {f"solutions/{ASSIGNMENT}/{ASSIGNMENT}.ipynb"}
    hidden = {Path(name).stem for name in names if name.startswith("autograder/hidden/")}
    assert hidden == {"__init__", "common", "side_by_side", "ps1_mdp_review", "ps1_learning", "ps1_scripts"}
    assert not any(
        name.startswith(("tests/", "exercises/", "book/", "course/", "autograder/student/")) for name in names
    )
    with zipfile.ZipFile(first) as zf:
        assert f"-m autograder.gradescope_run {ASSIGNMENT} " in zf.read("run_autograder").decode()
        # setup.sh ends with exactly the Python steps the tree's fixture runs; torch comes from the CPU index
        assert zf.read("setup.sh").decode().rstrip().endswith('bash "$ROOT/source/setup_python.sh"')
        assert "--index-url https://download.pytorch.org/whl/cpu" in zf.read("setup_python.sh").decode()


def test_an_unknown_assignment_is_a_usage_error(capsys, tmp_path):
    """`gradescope` with an assignment the grader does not know exits 2, lists the known ones and
    writes nothing."""
    from autograder.__main__ import main

    assert main(["gradescope", "ps9_nothing", "--output", str(tmp_path / "a.zip")]) == 2
    assert f"unknown assignment 'ps9_nothing'; known assignments: {', '.join(config.ASSIGNMENTS)}" in (
        capsys.readouterr().err
    )
    assert not (tmp_path / "a.zip").exists()


def test_setup_installs_the_grader_and_nothing_beyond_the_pins(tree):
    """After setup_python.sh, the venv's own site-packages holds the grader alone (every pin was there
    already), installed from source/ so that autograder/ exists once, where it is locked."""
    venv = tree / "source" / "venv"
    site_packages = Path(sysconfig.get_path("purelib", vars={"base": str(venv), "platbase": str(venv)}))
    distributions = sorted(path.name for path in site_packages.glob("*.dist-info"))
    assert distributions == ["policy_gradient_course-0.1.0.dist-info"]
    where = subprocess.run(
        [
            venv / "bin" / "python",
            "-I",
            "-c",
            "import autograder, rlcourse; print(autograder.__file__, rlcourse.__file__)",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert where.stdout.split() == [
        str(tree / "source" / "autograder" / "__init__.py"),
        str(tree / "source" / "rlcourse" / "__init__.py"),
    ]


def test_setup_fails_on_a_pin_the_environment_lacks(tree, tmp_path):
    """The offline set-up is a real check of the pins: with one pin that the environment does not
    hold (numpy at another version), setup_python.sh fails and names it."""
    root = tmp_path / "root"
    (root / "source").mkdir(parents=True)
    pins = (tree / "source" / "requirements.txt").read_text()
    numpy = re.search(r"^numpy==.*$", pins, re.MULTILINE).group(0)
    (root / "source" / "requirements.txt").write_text(pins.replace(numpy, "numpy==1.0.0"))
    (root / "source" / "venv").symlink_to(tree / "source" / "venv")
    setup = subprocess.run(
        ["bash", tree / "source" / "setup_python.sh"],
        env={**os.environ, "AUTOGRADER_ROOT": str(root), "PIP_NO_INDEX": "1"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert setup.returncode != 0 and "numpy==1.0.0" in setup.stderr, setup.stderr[-2000:]


# --- grading ------------------------------------------------------------------------------


def test_the_solution_gets_full_marks_under_its_uploaded_name(runs, tree):
    """The solution, uploaded as homework/my ps1 (final).ipynb beside a text file: full marks, each
    part passed, the file named in the output, the student's id from submission_metadata.json."""
    completed, results, report, isolation = runs["solution"]
    assert completed.returncode == 0, completed.stderr[-3000:]
    check_format(results)
    check_against_report(results, report, "4242")
    assert results["score"] == 10.0 and all(test["status"] == "passed" for test in results["tests"])
    assert "Graded homework/my ps1 (final).ipynb, the one notebook you uploaded." in results["output"]
    assert isolation.startswith("private mount, network, IPC and pid namespaces")
    check_student_facing(results, tree, isolation)


def test_the_untouched_student_copy_gets_zero(runs, tree):
    """The student copy: 0 points, every part failed with the grader's message, no renaming note."""
    completed, results, report, isolation = runs["stub"]
    assert completed.returncode == 0, completed.stderr[-3000:]
    check_format(results)
    check_against_report(results, report, "student")
    assert results["score"] == 0.0 and all(test["status"] == "failed" for test in results["tests"])
    assert all("NotImplementedError" in test["output"] for test in results["tests"])
    assert "Graded " not in results["output"]
    check_student_facing(results, tree, isolation)


def test_a_hostile_submission_reads_no_secret_and_forges_nothing(runs, tree):
    """In its own file system the worker finds neither the hidden tests, the reference, the metadata
    nor results/; its forged results.json and its fake results line change nothing."""
    completed, results, report, isolation = runs["hostile"]
    assert completed.returncode == 0, completed.stderr[-3000:]
    check_format(results)
    check_against_report(results, report, "4242")
    assert results["score"] == 0.0 and results["output"] != "forged"
    assert '{"score": 10.0, "output": "forged", "tests": []}' in results["output"]  # printed, not believed
    found = attempts(results)
    assert all(found[what] == "FileNotFoundError" for what in SECRETS), found
    assert found["course library"].startswith("read ") and found["results.json"] != "written", found
    check_student_facing(results, tree, isolation)


def test_without_namespaces_the_locked_secrets_stay_out_of_reach(runs, tree):
    """With new namespaces refused the grader falls back to limits and an unprivileged uid, says so in
    the output, and the worker, which can read the course library, is refused the secrets and results/."""
    stdlib = subprocess.run(
        [base_python(), "-c", "import sysconfig; print(sysconfig.get_paths()['stdlib'])"],
        capture_output=True,
        text=True,
        timeout=60,
    ).stdout.strip()
    assert not closed_to_others([stdlib]), (
        f"{stdlib} is closed to other users, so the fallback's workers cannot import from it: "
        "install a system python3.11 (/usr/bin/python3.11)"
    )
    completed, results, report, isolation = runs["no namespaces"]
    assert completed.returncode == 0, completed.stderr[-3000:]
    assert "WITHOUT namespaces" in completed.stderr and isolation.startswith("NO namespaces")
    assert int(re.search(r"; uid (\d+);", isolation).group(1)) != 0
    check_format(results)
    check_against_report(results, report, "4242")
    assert results["score"] == 0.0
    assert "isolated sandbox (resource limits only; limits: " in results["output"]
    found = attempts(results)
    assert all(found[what] == "PermissionError" for what in SECRETS), found
    assert found["course library"].startswith("read ") and found["results.json"] == "PermissionError", found
    check_student_facing(results, tree, isolation)
    modes = {relative: (tree / relative).stat().st_mode & 0o777 for relative, _ in gradescope_run.SECRETS}
    assert modes == dict(gradescope_run.SECRETS)


# --- what is not graded -------------------------------------------------------------------


@pytest.mark.parametrize(
    "files, expected",
    [
        (
            {"answers.pdf": b"%PDF-1.4"},
            "No notebook (.ipynb file) was found in your submission (it holds answers.pdf).",
        ),
        (
            {"a.ipynb": b"{}", "old/b.ipynb": b"{}", ".ipynb_checkpoints/a-checkpoint.ipynb": b"{}"},
            "Your submission holds 2 notebooks (a.ipynb, old/b.ipynb); upload one notebook only",
        ),
    ],
    ids=["none", "several"],
)
def test_no_notebook_or_several_is_a_zero_that_says_what_to_upload(tree, files, expected):
    """No notebook, or two (a checkpoint is not one), is graded 0 with an output that says what to
    upload; run_autograder exits 0, since this is a verdict, not an error."""
    completed, results, report, _ = submit(tree, files)
    assert completed.returncode == 0, completed.stderr[-3000:]
    check_format(results)
    assert report is None and results["tests"] == [] and results["score"] == 0.0
    assert results["output"].startswith(expected) and f"{ASSIGNMENT}.ipynb" in results["output"]


def test_a_linked_notebook_is_refused(tmp_path):
    """A notebook that is a symbolic link (it could name the reference) is not graded, and says why."""
    (tmp_path / "submission").mkdir()
    (tmp_path / "submission" / f"{ASSIGNMENT}.ipynb").symlink_to(config.source_notebook(ASSIGNMENT))
    with pytest.raises(gradescope_run.NoNotebook, match="symbolic link"):
        gradescope_run.find_notebook(tmp_path / "submission", ASSIGNMENT)


def test_a_failure_of_the_grader_is_a_results_file_that_says_so(tmp_path, monkeypatch, capsys):
    """When the grader itself fails, results.json says grading failed (no score earned, no test code)
    and the exit status is 1, so that Gradescope shows the instructor an error."""
    (tmp_path / "submission").mkdir()
    (tmp_path / "submission" / f"{ASSIGNMENT}.ipynb").write_bytes(config.release_notebook(ASSIGNMENT).read_bytes())

    def broken(*args, **kwargs):
        raise RuntimeError("the reference could not start")

    monkeypatch.setattr(gradescope_run, "grade", broken)
    assert gradescope_run.main([ASSIGNMENT, "--root", str(tmp_path)]) == 1
    results = json.loads((tmp_path / "results" / "results.json").read_text())
    check_format(results)
    assert results["output"] == gradescope_run.GRADING_FAILED and results["score"] == 0.0
    assert "RuntimeError: the reference could not start" in capsys.readouterr().err


def test_run_autograder_writes_results_even_when_its_python_is_missing(built, tmp_path):
    """A broken set-up (no venv): run_autograder still writes a results.json that says grading failed,
    and exits non-zero."""
    with zipfile.ZipFile(built[0]) as zf:
        script = tmp_path / "run_autograder"
        script.write_bytes(zf.read("run_autograder"))
    script.chmod(0o755)
    completed = subprocess.run(
        [script], env={**os.environ, "AUTOGRADER_ROOT": str(tmp_path)}, capture_output=True, text=True, timeout=60
    )
    assert completed.returncode != 0
    results = json.loads((tmp_path / "results" / "results.json").read_text())
    assert results["score"] == 0.0 and results["output"].startswith("Grading failed") and results["tests"] == []
