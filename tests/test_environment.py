"""The environment files: exact pins, requirements.txt and environment.yml in agreement, and the two commands
(`make book`, `make test`) that set everything up on a fresh clone."""

import os
import re
import shlex
import shutil
import subprocess

import pytest
import yaml
from packaging.requirements import InvalidRequirement, Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version


def parse_pins(lines, source):
    """{canonical name: version} for a list of requirement lines, refusing anything but an exact `name==version`.

    Blank lines and comments (whole-line or after the pin) are skipped. A name listed twice is an error,
    even if spelled differently (`jupyter_core` and `jupyter-core` are the same package).
    """
    pins = {}
    for number, raw in enumerate(lines, start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        where = f"{source}, line {number}: {raw.strip()!r}"
        try:
            requirement = Requirement(line)
        except InvalidRequirement as error:
            pytest.fail(f"{where} is not a requirement ({error})")
        specifiers = list(requirement.specifier)
        assert len(specifiers) == 1 and specifiers[0].operator == "==", f"{where} is not an exact == pin"
        assert "*" not in specifiers[0].version, f"{where} is a wildcard, not an exact pin"
        assert requirement.url is None and requirement.marker is None, f"{where} should be a plain pin"
        name = canonicalize_name(requirement.name)
        assert name not in pins, f"{where} pins {requirement.name} a second time"
        pins[name] = specifiers[0].version
    return pins


@pytest.fixture
def requirements(repo_root):
    """The pins of requirements.txt."""
    return parse_pins((repo_root / "requirements.txt").read_text().splitlines(), "requirements.txt")


@pytest.fixture
def environment(repo_root):
    """environment.yml, parsed."""
    return yaml.safe_load((repo_root / "environment.yml").read_text())


def pip_section(environment):
    """The list under `- pip:` in environment.yml's dependencies."""
    sections = [d["pip"] for d in environment["dependencies"] if isinstance(d, dict) and "pip" in d]
    assert len(sections) == 1, "environment.yml needs exactly one `- pip:` list under dependencies"
    return sections[0]


def test_requirements_are_exact_pins(requirements):
    """requirements.txt holds only exact `name==version` pins (parse_pins fails on anything else), and a good many."""
    assert len(requirements) > 20


def test_pin_parser_refuses_loose_requirements():
    """The check above has teeth: a range, a bare name, a wildcard and a duplicate are all refused."""
    for bad in (["numpy>=2"], ["numpy"], ["numpy==2.*"], ["numpy~=2.4"], ["numpy==2.4.6", "NumPy==2.4.6"]):
        with pytest.raises(AssertionError):
            parse_pins(bad, "example")
    assert parse_pins(["# a comment", "", "Jupyter_Core==5.9.1  # why"], "example") == {"jupyter-core": "5.9.1"}


def test_key_pins(requirements):
    """torch is pinned to 2.13.0, Jupyter Book to a 1.0.x release and nbgrader to a 0.9.x release."""
    assert requirements["torch"] == "2.13.0"
    assert Version(requirements["jupyter-book"]).release[:2] == (1, 0)
    assert Version(requirements["nbgrader"]).release[:2] == (0, 9)


def test_direct_dependencies_are_pinned(requirements, repo_root):
    """Every dependency pyproject.toml declares is pinned in requirements.txt, and so is the test runner."""
    import tomllib

    declared = tomllib.loads((repo_root / "pyproject.toml").read_text())["project"]["dependencies"]
    names = {canonicalize_name(Requirement(d).name) for d in declared} | {"pytest", "jupyter-book", "pyyaml"}
    assert names - set(requirements) == set()


def test_environment_yml_is_python_311_with_pip(environment):
    """environment.yml installs Python 3.11 and pip from conda; everything else comes through pip."""
    conda = [d for d in environment["dependencies"] if isinstance(d, str)]
    assert any(re.fullmatch(r"python\s*=\s*3\.11(\.\*|\.\d+)?", d) for d in conda), conda
    assert "pip" in conda


def test_environment_yml_has_the_same_pins(environment, requirements):
    """The pip list of environment.yml pins exactly the packages and versions of requirements.txt."""
    pins = parse_pins(pip_section(environment), "environment.yml")
    missing = {n: v for n, v in requirements.items() if n not in pins}
    extra = {n: v for n, v in pins.items() if n not in requirements}
    different = {n: (requirements[n], pins[n]) for n in requirements.keys() & pins.keys() if requirements[n] != pins[n]}
    assert not missing, f"in requirements.txt but not in environment.yml: {missing}"
    assert not extra, f"in environment.yml but not in requirements.txt: {extra}"
    assert not different, f"pinned differently (requirements.txt, environment.yml): {different}"


def makefile_targets(makefile_text):
    """The names of the rules in a Makefile (`name: ...` lines, not `NAME := value` assignments)."""
    return set(re.findall(r"^([A-Za-z0-9_.-]+)\s*:(?!=)", makefile_text, flags=re.MULTILINE))


def test_makefile_targets(repo_root):
    """The Makefile has the targets `book`, `test` and `help`, and declares them phony."""
    text = (repo_root / "Makefile").read_text()
    targets = makefile_targets(text)
    assert {"book", "test", "help"} <= targets
    phony = set(re.search(r"^\.PHONY:(.*)$", text, flags=re.MULTILINE).group(1).split())
    assert {"book", "test", "help"} <= phony


def test_book_is_built_with_warnings_as_errors(repo_root):
    """BOOK_FLAGS, the flags `make book` passes to jupyter-book, include -W: a warning fails the build."""
    match = re.search(r"^BOOK_FLAGS\s*:?=(.*)$", (repo_root / "Makefile").read_text(), flags=re.MULTILINE)
    assert match, "the Makefile defines BOOK_FLAGS"
    assert "-W" in shlex.split(match.group(1))


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_help_lists_the_commands(repo_root):
    """`make help` runs without setting anything up and lists `make book` and `make test`."""
    result = subprocess.run(["make", "--no-print-directory", "help"], cwd=repo_root, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert re.search(r"make book\s", result.stdout) and re.search(r"make test\s", result.stdout), result.stdout


def headings_outside_code(markdown):
    """(position, level) of each Markdown heading, skipping lines inside ``` or ~~~ fences
    (where `# comment` is a shell comment, not a heading)."""
    headings, fence, position = [], None, 0
    for line in markdown.splitlines(keepends=True):
        stripped = line.lstrip()
        if fence is None and stripped[:3] in ("```", "~~~"):
            fence = stripped[:3]
        elif fence is not None and stripped.startswith(fence):
            fence = None
        elif fence is None and (match := re.match(r"(#{1,6})\s", line)):
            headings.append((position, len(match.group(1))))
        position += len(line)
    return headings


def test_readme_starts_with_the_two_commands(repo_root):
    """README.md names `make book` and `make test` before any other section: at the top or in the first
    section under the title, before the second section starts."""
    readme = repo_root / "README.md"
    if not readme.exists():
        pytest.skip("README.md does not exist yet")
    text = readme.read_text()
    sections = [position for position, level in headings_outside_code(text) if level >= 2]
    second_section = sections[1] if len(sections) > 1 else len(text)
    for command in ("make book", "make test"):
        assert command in text, f"README.md does not mention `{command}`"
        assert text.index(command) < second_section, f"`{command}` should come before any other section"


def test_readme_heading_finder():
    """The heading finder used above ignores `#` lines inside code fences."""
    text = "# Title\n\n```bash\n# not a heading\nmake book\n```\n\n## Two\n### Three\n"
    assert [level for _, level in headings_outside_code(text)] == [1, 2, 3]


def test_ci_runs_make_test(repo_root):
    """.ci/run is an executable shell script that fails on the first error and runs `make test`."""
    script = repo_root / ".ci" / "run"
    assert os.access(script, os.X_OK), ".ci/run must be executable"
    lines = script.read_text().splitlines()
    assert lines[0].startswith("#!") and "sh" in lines[0]
    commands = [line.split("#", 1)[0].strip() for line in lines[1:]]
    assert any(re.fullmatch(r"(exec\s+)?make\s+test", c) for c in commands), "no `make test` line"
    assert any(re.match(r"set\s+-\w*e", c) for c in commands), "the script should stop at the first error (set -e)"
