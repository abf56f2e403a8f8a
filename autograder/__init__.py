"""The trusted grader of the course module (instructor side; see README.md here)."""
