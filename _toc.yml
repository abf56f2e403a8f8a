# Table of contents: only these pages are built.
format: jb-book
root: book/intro
chapters:
  - file: book/mdp_review
