# Jupyter Book 1.x configuration. The book's root is the repository root; its pages
# live in book/ and only the files named in _toc.yml are built.
title: Policy Gradient Methods
author: The course staff
copyright: "2026"
logo: ""
only_build_toc_files: true
exclude_patterns:
  - .venv
  - _build
  - solutions
  - exercises
  - autograder
  - tests
  - benchmarks
  - README.md
  # Hidden folders (.pytest_cache, .git, ...): the table-of-contents filter skips
  # them when listing files, so Sphinx would otherwise pick up their markdown.
  - ".*"
  - "**/.*"

execute:
  # Every chapter is executed; outputs are cached in _build/.jupyter_cache, so a
  # rebuild with nothing changed re-executes nothing.
  execute_notebooks: cache
  timeout: 300
  allow_errors: false

parse:
  myst_enable_extensions:
    - amsmath
    - dollarmath
    - colon_fence
    - deflist
    - substitution

bibtex_bibfiles:
  - book/references.bib

sphinx:
  extra_extensions:
    - sphinx_exercise
    - sphinx_proof
  config:
    bibtex_reference_style: author_year
    html_show_copyright: false
    nb_execution_show_tb: true
    suppress_warnings: []
