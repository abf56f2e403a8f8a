"""The reference agents of an assignment, loaded for the book's figures.

Why this module exists: the book shows *results* of the agents the exercises ask for
(learning curves, learned values), never their code, because that code is the solution
students write. A chapter that needs those agents therefore loads them while the book
is built, in a cell the rendered page does not show:

    import reference_agents
    agents = reference_agents.load("ps1_mdp_review")
    QLearning = agents["QLearning"]

They come from the one place they are written, the instructor's source notebook
solutions/<assignment>/<assignment>.ipynb: its locked cells and its solution cells are
run in order, the way the grader builds a program from a notebook (test cells, demos and
markdown are left out, so no hidden test runs). There is no second copy of any agent.
"""

from __future__ import annotations

from autograder.in_kernel import reference_namespace


def load(assignment: str) -> dict:
    """The namespace left by running the reference program of `assignment`: a dict from
    each name its cells define (classes, the MDP, imports) to its value.

    The program runs once per assignment and process; later calls return the same dict,
    so treat it as read-only (build new agents from its classes instead). Raises
    ValueError for an unknown assignment.
    """
    return reference_namespace(assignment)
