"""nbgrader's configuration for this course.

Point every nbgrader command at this file, for example from the repository root:

    nbgrader generate_assignment ps1_mdp_review --JupyterApp.config_file=autograder/nbgrader_config --force

(`make exercises` does this for every assignment). nbgrader's command line has no working
`--config` alias (its own aliases replace Jupyter's), hence --JupyterApp.config_file; give
the path without ".py": nbgrader appends ".py" when it checks that the file exists, and
warns "No nbgrader_config.py file found" (but still loads it) if the path already ends
in ".py". With a config file named this way nbgrader does not read ~/.jupyter's
nbgrader_config.py, so a personal configuration cannot change how the course is built.
Every path below is computed from this file's own location, so the commands work from
any working directory and in any clone.

nbgrader runs the `alembic` command when it creates a gradebook, so the virtualenv's
bin/ folder must be on PATH (make does that).

Layout:
    solutions/<assignment>/   the instructor's source notebooks (nbgrader's "source")
    exercises/<assignment>/   the generated student copies (nbgrader's "release")
    course/                   everything produced while grading: submitted/, autograded/,
                              feedback/ and gradebook.db (never committed, see .gitignore)
"""

from pathlib import Path

c = get_config()  # noqa: F821 (traitlets defines get_config while it loads this file)

REPO_ROOT = Path(__file__).resolve().parent.parent
COURSE_DIR = REPO_ROOT / "course"

c.CourseDirectory.root = str(REPO_ROOT)
c.CourseDirectory.source_directory = "solutions"
c.CourseDirectory.release_directory = "exercises"
c.CourseDirectory.submitted_directory = "course/submitted"
c.CourseDirectory.autograded_directory = "course/autograded"
c.CourseDirectory.feedback_directory = "course/feedback"
# Where `nbgrader generate_solution` and `generate_assignment --source_with_tests` write,
# so that nothing lands at the top level of the repository.
c.CourseDirectory.solution_directory = "course/solution"
c.CourseDirectory.source_with_tests_directory = "course/source_with_tests"
# An absolute path, the way nbgrader writes its own default: sqlite:////abs/path/gradebook.db
c.CourseDirectory.db_url = f"sqlite:///{COURSE_DIR / 'gradebook.db'}"

# The student copies carry no outputs, execution counts or timing metadata, so that
# regenerating them gives the same bytes.
c.ClearOutput.remove_metadata_fields = {"collapsed", "scrolled", "execution", "ExecuteTime"}

# SQLite creates the gradebook file but not its folder.
try:
    COURSE_DIR.mkdir(exist_ok=True)
except OSError:  # a read-only checkout: commands that need the gradebook will say so
    pass
