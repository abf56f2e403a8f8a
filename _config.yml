# Jupyter Book 1.x configuration. The book's root is the repository root; its pages
# live in book/ (chapters) and exercises/ (the student copies, shown unexecuted), and
# only the files named in _toc.yml are built.
title: Policy Gradient Methods
author: The course staff
copyright: "2026"
logo: ""
only_build_toc_files: true
exclude_patterns:
  - .venv
  - _build
  - solutions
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
  # The exercise pages are the student copies: shown as they are, never run.
  exclude_patterns:
    - "exercises/*/*"

# Point this one setting at your own copy of the repository: the repository button and
# the Binder, Colab and JupyterHub launch buttons of every notebook page are built from it.
repository:
  url: https://github.com/example-course/policy-gradient-methods
  branch: main

launch_buttons:
  notebook_interface: jupyterlab
  binderhub_url: https://mybinder.org
  colab_url: https://colab.research.google.com
  # Your JupyterHub (students open the notebook there through nbgitpuller).
  jupyterhub_url: https://jupyterhub.example.edu

html:
  favicon: book/favicon.png
  use_repository_button: true
  use_issues_button: false
  use_edit_page_button: false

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
  local_extensions:
    # MathJax served from the book itself, so math renders with no network.
    local_mathjax: book/_ext
    # Two upstream quirks that print errors in every reader's browser console.
    clean_console: book/_ext
  config:
    bibtex_reference_style: author_year
    html_show_copyright: false
    nb_execution_show_tb: true
    suppress_warnings: []
