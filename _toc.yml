# Table of contents: only these pages are built. Each chapter is followed by its
# exercise notebook (the student copy from exercises/, shown unexecuted).
format: jb-book
root: book/intro
chapters:
  - file: book/mdp_review
    sections:
      - file: exercises/ps1_mdp_review/ps1_mdp_review
