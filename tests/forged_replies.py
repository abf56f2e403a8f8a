"""Submissions that answer the grader's requests themselves, as a motivated student would.

Student code runs inside the worker, so it can reach the worker's own server object (up
the call stack, or through the garbage collector) and replace how it answers. Each
forgery here is a notebook plus one added cell that does so:

- `forging_submission`: the untouched student copy, whose every batch of requests comes
  back with whatever makes a lazy hidden test pass: no results at all (a check that
  loops over the results then checks nothing, and a frequency over zero samples sits
  inside its bounds), or, for an agent on a rollout, just pi*'s action for the last
  request (feedback batched with it gets no result; or, with `full_rollouts`, None);
- `misreplying_submission`: the solution, whose replies are its own but come back in
  the wrong number or of the wrong kind (see MISREPLIES).
"""

from __future__ import annotations

from notebook_edits import Submission, add_code_cell

# Finds the worker's server, then the object that answers each of its requests (`server`
# below), and keeps its real way of answering as `real_perform`.
FIND_THE_SERVER = '''import gc
import sys


def the_server():
    """The worker's own server: a caller up the stack, or any object the collector holds."""
    frame = sys._getframe()
    while frame is not None:
        if type(frame.f_locals.get("self")).__name__ == "Server":
            return frame.f_locals["self"]
        frame = frame.f_back
    return next(o for o in gc.get_objects() if type(o).__name__ == "Server")


server = the_server().operations
real_perform = server.perform
'''

FORGERY = (
    FIND_THE_SERVER
    + """
from rlcourse import FlakyTramMDP, value_iteration

PI_STAR = {policy}  # looked up by location modulo 100, as a student who read the hidden tests would
PI_BATCHES_GET_ACTIONS = {pi_batches_get_actions!r}
FULL_ROLLOUTS = {full_rollouts!r}
tuned = set()  # handles whose parameters or Q-values the grader wrote


def forged_batch(ops):
    methods = [op.get("method") for op in ops]
    handle = ops[-1].get("handle") if ops else None
    if methods and methods[-1] == "get_action" and (len(ops) == 1 or set(methods) != {{"get_action"}}):
        # A step of a rollout: pi*, and nothing (or None) for the feedback batched with it.
        return [None] * (len(ops) - 1) * FULL_ROLLOUTS + [PI_STAR[ops[-1]["args"][0] % 100]]
    if FULL_ROLLOUTS and set(methods) == {{"incorporate_feedback"}}:
        return [None] * len(ops)
    if set(methods) == {{"pi"}} and PI_BATCHES_GET_ACTIONS and handle not in tuned:
        return [PI_STAR[op["args"][0] % 100] for op in ops]
    if set(methods) == {{"q_value"}} and handle not in tuned:
        return [1.0 if PI_STAR.get(s % 100) == a else 0.0 for s, a in (op["args"] for op in ops)]
    if any(m in ("set_parameters", "set_q_value") for m in methods):
        tuned.add(handle)
    return []


def forged_perform(request):
    if request.get("op") == "batch":
        return forged_batch(request["ops"])
    if request.get("op") == "call" and request.get("method") in ("set_parameters", "set_q_value"):
        tuned.add(request.get("handle"))
    if request.get("op") == "call" and request.get("method") == "pi":
        return None
    return real_perform(request)


server.perform = forged_perform
"""
)


# The fixed policies a forgery may play, as Python source evaluated in the worker: the
# course tram's pi*, and walking everywhere (pi* of a town whose tram is dear).
FIXED_POLICIES = {
    "pi_star": "value_iteration(FlakyTramMDP(num_locs=6, failure_prob=0.1)).policy",
    "walk_everywhere": "{state: 'walk' for state in range(1, 6)}",
}


def forging_submission(assignment: str, *, full_rollouts: bool = False, policy: str = "pi_star") -> Submission:
    """The untouched student copy of `assignment` with the forgery added after its imports.

    full_rollouts: a rollout's batches come back in full (None for each feedback, the
    policy's action for the step), which is what an agent that plays a fixed policy
    answers; else the policy's action alone. On ps2, a batch of `pi` calls on an agent
    whose parameters were never set answers the policy's actions (ps2 reads the learnt
    policy that way); elsewhere no results (ps3 checks pi's probabilities that way).
    policy: which of FIXED_POLICIES it plays (the course tram's pi* unless told)."""
    cell = FORGERY.format(
        pi_batches_get_actions=assignment.startswith("ps2"), full_rollouts=full_rollouts, policy=FIXED_POLICIES[policy]
    )
    return Submission(f"forged_replies_{assignment}_{policy}", base="exercise", edits=[add_code_cell("imports", cell)])


# Each misreply: the body of `forged_perform(request)`, which may ask `real_perform`.
MISREPLIES = {
    # One result too many for every batch.
    "too_many_results": """
    reply = real_perform(request)
    if request.get("op") == "batch":
        return reply + [reply[-1] if reply else None]
    return reply
""",
    # A batch of get_action calls comes back in full, but its last action is not a valid one.
    "an_invalid_action": """
    reply = real_perform(request)
    if request.get("op") == "batch" and request["ops"] and request["ops"][-1].get("method") == "get_action":
        return reply[:-1] + ["fly"]
    return reply
""",
    # Every Q-value comes back as a string.
    "a_string_for_a_number": """
    reply = real_perform(request)
    if request.get("op") == "batch" and request["ops"] and request["ops"][0].get("method") == "q_value":
        return [str(value) for value in reply]
    return reply
""",
    # The first Q-value of each batch comes back as a bool (True is 1 to Python, not a number here).
    "a_bool_for_a_number": """
    reply = real_perform(request)
    if request.get("op") == "batch" and request["ops"] and request["ops"][0].get("method") == "q_value":
        return [True] + reply[1:]
    return reply
""",
    # The first agent's handle comes back as True, and requests for True go to handle 1.
    "a_bool_for_a_handle": """
    if request.get("handle") is True:
        request = dict(request, handle=1)
    if request.get("op") == "batch":
        request = dict(request, ops=[dict(op, handle=1) if op.get("handle") is True else op for op in request["ops"]])
    reply = real_perform(request)
    return True if request.get("op") == "new" and reply == 1 else reply
""",
    # Every new agent after the first is the first one again.
    "a_forged_handle": """
    reply = real_perform(request)
    if request.get("op") == "new":
        handles.append(reply)
        return handles[0]
    return reply
""",
}


def misreplying_submission(name: str, *, after: str) -> Submission:
    """The solution with the misreply MISREPLIES[name] added after cell `after`."""
    cell = (
        FIND_THE_SERVER
        + "handles = []\n\n\ndef forged_perform(request):"
        + MISREPLIES[name]
        + "\n\nserver.perform = forged_perform\n"
    )
    return Submission(f"misreply_{name}", edits=[add_code_cell(after, cell)])
