"""Submissions of ps3_policy_gradient that the grader must judge right: classic bugs
(mutants, among them the two of the lecture's own code) and a correct agent written
another way."""

from __future__ import annotations

from notebook_edits import Edit, Mutant, Submission, replace_answer

ASSIGNMENT = "ps3_policy_gradient"
ANSWER = "answer_reinforce"
ALL_PARTS = ("policy", "sampling", "feedback", "learning")

# Two parts the regrading test grades twice.
REGRADE_PARTS = ("policy", "feedback")
# What the solution earns, all parts together.
TOTAL_POINTS = 10

LOSS = "loss = -utility * torch.stack(log_probabilities).sum()"
SOFTMAX = "return torch.softmax(logits[rows], dim=0)"
SAMPLE = "return self.rng.choices(self.actions(state), weights=probabilities)[0]"
ONE_STEP = """        log_probabilities = [
            torch.log(self.pi(step_state)[self.actions(step_state).index(step_action)])
            for step_state, step_action, _ in self.rollout
        ]
        loss = -utility * torch.stack(log_probabilities).sum()
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
"""

MUTANTS = [
    # The lecture's first version: imitation of its own rollouts, whatever they earned.
    Mutant(
        "no utility weighting", (Edit(ANSWER, LOSS, "loss = -torch.stack(log_probabilities).sum()"),), ("feedback",)
    ),
    Mutant(
        "wrong sign of the loss",
        (Edit(ANSWER, LOSS, "loss = utility * torch.stack(log_probabilities).sum()"),),
        ("feedback", "learning"),
    ),
    Mutant(
        "softmax over every action, then the valid ones kept (unnormalised)",
        (Edit(ANSWER, SOFTMAX, "return torch.softmax(logits, dim=0)[rows]"),),
        ("policy",),
    ),
    Mutant(
        "softmax over every action (unmasked)",
        (Edit(ANSWER, SOFTMAX, "return torch.softmax(logits, dim=0)"),),
        ("policy",),
    ),
    Mutant("exponentials not normalised", (Edit(ANSWER, SOFTMAX, "return torch.exp(logits[rows])"),), ("policy",)),
    Mutant(
        "argmax instead of sampling",
        (Edit(ANSWER, SAMPLE, "return self.actions(state)[int(torch.argmax(torch.tensor(probabilities)))]"),),
        ("sampling",),
    ),
    # The lecture's later version: it samples among every action, invalid ones included.
    Mutant(
        "sampling among every action, invalid ones included",
        (
            Edit(
                ANSWER,
                SAMPLE,
                "all_probabilities = torch.softmax(self.model(self.phi(state)), dim=0)\n"
                "        return self.all_actions[int(torch.multinomial(all_probabilities, 1, "
                "generator=self.generator))]",
            ),
        ),
        ("sampling",),
    ),
    Mutant(
        "rollout not reset",
        (Edit(ANSWER, "        self.rollout = []\n        ### END SOLUTION", "        ### END SOLUTION"),),
        ("feedback",),
    ),
    Mutant(
        "an optimizer step per transition",
        (
            Edit(
                ANSWER,
                ONE_STEP,
                """        for step_state, step_action, _ in self.rollout:
            probabilities = self.pi(step_state)
            loss = -utility * torch.log(probabilities[self.actions(step_state).index(step_action)])
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
""",
            ),
        ),
        ("feedback",),
    ),
    Mutant(
        "updating at every step of the rollout",
        (
            Edit(ANSWER, "        if not is_end:\n            return\n", ""),
            Edit(
                ANSWER,
                "        self.rollout = []\n        ### END",
                "        if is_end:\n            self.rollout = []\n        ### END",
            ),
        ),
        ("feedback",),
    ),
    Mutant(
        "discount ignored", (Edit(ANSWER, "sum(self.discount ** t * step_reward", "sum(step_reward"),), ("feedback",)
    ),
    # The lecture's loss: cross-entropy over every action, so invalid logits get gradients.
    # Issue 14. Randomness from a generator other agents share: two agents built with the
    # same seed choose differently.
    Mutant(
        "sampling with torch's global generator",
        (Edit(ANSWER, SAMPLE, "return self.actions(state)[int(torch.multinomial(torch.tensor(probabilities), 1))]"),),
        ("sampling",),
    ),
    Mutant(
        "sampling with Python's random module",
        (Edit(ANSWER, SAMPLE, "return random.choices(self.actions(state), weights=probabilities)[0]"),),
        ("sampling",),
    ),
    # Always the likelier action, with a pi that agrees (one-hot on it): checked against its
    # own pi alone, get_action looked right.
    Mutant(
        "argmax, with a one-hot pi to match",
        (
            Edit(
                ANSWER,
                SOFTMAX,
                "probabilities = torch.softmax(logits[rows], dim=0)\n"
                "        return (probabilities == probabilities.max()).float()",
            ),
            Edit(ANSWER, SAMPLE, "return self.actions(state)[probabilities.index(max(probabilities))]"),
        ),
        ("sampling",),
    ),
    # "An agent never sees the MDP": these read the notebook's own tram instead of self.actions.
    Mutant(
        "get_action reads the notebook's mdp",
        (Edit(ANSWER, SAMPLE, "return self.rng.choices(mdp.actions(state), weights=probabilities)[0]"),),
        ("sampling",),
    ),
    Mutant(
        "incorporate_feedback reads the notebook's mdp",
        (
            Edit(
                ANSWER, "[self.actions(step_state).index(step_action)]", "[mdp.actions(step_state).index(step_action)]"
            ),
        ),
        ("feedback",),
    ),
    # A controller that plays the course tram's pi* (from value iteration), learning nothing;
    # its pi says so (one-hot on pi*'s action).
    Mutant(
        "a fixed controller that plays pi* of the course tram",
        (
            Edit(
                ANSWER,
                SOFTMAX,
                "best = optimal.policy[state]\n"
                "        return torch.tensor([1.0 if a == best else 0.0 for a in self.actions(state)])",
            ),
            Edit(ANSWER, SAMPLE, "return self.actions(state)[probabilities.index(max(probabilities))]"),
            Edit(ANSWER, "self.rollout.append((state, action, reward))", "return"),
        ),
        ("sampling", "learning"),
    ),
    # The first len(valid) rows instead of each action's own row: right for the default
    # order of all_actions only.
    Mutant(
        "pi from the first rows of theta",
        (
            Edit(
                ANSWER,
                "rows = [self.all_actions.index(action) for action in self.actions(state)]",
                "rows = list(range(len(self.actions(state))))",
            ),
        ),
        ("policy",),
    ),
    Mutant(
        "pi reads the notebook's mdp",
        (
            Edit(
                ANSWER,
                "rows = [self.all_actions.index(action) for action in self.actions(state)]",
                "rows = [self.all_actions.index(action) for action in mdp.actions(state)]",
            ),
        ),
        ("policy",),
    ),
    Mutant(
        "cross-entropy over every action in the loss",
        (
            Edit(
                ANSWER,
                ONE_STEP,
                """        targets = torch.tensor([self.all_actions.index(a) for _, a, _ in self.rollout])
        logits = torch.stack([self.model(self.phi(s)) for s, _, _ in self.rollout])
        loss = utility * torch.nn.functional.cross_entropy(logits, targets, reduction="sum")
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
""",
            ),
        ),
        ("feedback",),
    ),
]

# A correct agent written differently: masked logits and log_softmax, torch.multinomial
# with the agent's generator, the utility accumulated backwards, the buffer kept as two
# lists and cleared in place, the loss as one vectorised expression.
VARIANT_REINFORCE = """class Reinforce(LinearSoftmaxAgent):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.visited, self.rewards = [], []

    def _log_pi(self, state):
        logits = self.model(self.phi(state))
        valid = torch.tensor([a in self.actions(state) for a in self.all_actions])
        masked = logits.masked_fill(~valid, float("-inf"))
        log_all = torch.log_softmax(masked, dim=-1)
        order = torch.tensor([self.all_actions.index(a) for a in self.actions(state)], dtype=torch.long)
        return log_all.index_select(0, order)

    def pi(self, state):
        return self._log_pi(state).exp()

    def get_action(self, state):
        with torch.no_grad():
            probs = self.pi(state)
        index = torch.multinomial(probs, num_samples=1, generator=self.generator).item()
        return self.actions(state)[index]

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        self.visited.append((state, action))
        self.rewards.append(float(reward))
        if is_end:
            utility = 0.0
            for r in reversed(self.rewards):
                utility = r + self.discount * utility
            terms = torch.cat([self._log_pi(s)[self.actions(s).index(a)].reshape(1) for s, a in reversed(self.visited)])
            self.optimizer.zero_grad()
            (terms.sum() * (-utility)).backward()
            self.optimizer.step()
            self.visited.clear()
            self.rewards.clear()
"""


# A correct agent written another way: Masked logits and log_softmax, torch.multinomial, the utility accumulated
# backwards, other buffers.
VARIANT = Submission("variant", edits=[replace_answer(ANSWER, VARIANT_REINFORCE)])

# Every correct agent written another way: each must get full marks under every seed.
VARIANTS = [VARIANT]


def mutant_submission(mutant: Mutant) -> Submission:
    name = "".join(c if c.isalnum() else "_" for c in mutant.name)
    return Submission(name, edits=list(mutant.edits))


# --- More students: correct agents written as different students would ------------

# Numpy for the sampling: the cumulative probabilities and a uniform from self.rng; pi
# by gather; the rollout kept as dicts, the utility summed forwards with a running factor.
NUMPY_STUDENT = """import numpy as np


class Reinforce(LinearSoftmaxAgent):
    def pi(self, state):
        logits = self.model(self.phi(state))
        rows = torch.tensor([self.all_actions.index(a) for a in self.actions(state)])
        return torch.softmax(logits.gather(0, rows), dim=0)

    def get_action(self, state):
        with torch.no_grad():
            p = self.pi(state).numpy().astype(np.float64)
        index = int(np.searchsorted(np.cumsum(p), self.rng.random(), side="right"))
        return self.actions(state)[min(index, len(p) - 1)]

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        self.rollout.append({"s": state, "a": action, "r": reward})
        if is_end:
            utility, factor = 0.0, 1.0
            for step in self.rollout:
                utility += factor * step["r"]
                factor *= self.discount
            loss = 0
            for step in self.rollout:
                loss = loss - utility * torch.log(self.pi(step["s"])[self.actions(step["s"]).index(step["a"])])
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            self.rollout = []
"""

# The log-sum-exp by hand; torch.multinomial with the agent's generator; log pi as the
# logit minus the log-sum-exp; the utility accumulated backwards.
LOGSUMEXP_STUDENT = """class Reinforce(LinearSoftmaxAgent):
    def valid_logits(self, state):
        logits = self.model(self.phi(state))
        return torch.stack([logits[self.all_actions.index(a)] for a in self.actions(state)])

    def pi(self, state):
        z = self.valid_logits(state)
        return torch.exp(z - torch.logsumexp(z, dim=0))

    def get_action(self, state):
        with torch.no_grad():
            weights = self.pi(state)
        return self.actions(state)[torch.multinomial(weights, 1, generator=self.generator).item()]

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        self.rollout.append((state, action, reward))
        if not is_end:
            return
        utility = 0.0
        for _, _, r in reversed(self.rollout):
            utility = r + self.discount * utility
        total = torch.zeros(())
        for s, a, _ in self.rollout:
            z = self.valid_logits(s)
            total = total + z[self.actions(s).index(a)] - torch.logsumexp(z, dim=0)
        self.optimizer.zero_grad()
        (-utility * total).backward()
        self.optimizer.step()
        self.rollout.clear()
"""

# Plain Python inverse-CDF sampling (a uniform from self.rng, probabilities subtracted
# until it falls below zero); the loss as Python's sum of the terms.
PLAIN_PYTHON_STUDENT = """class Reinforce(LinearSoftmaxAgent):
    def pi(self, state):
        scores = self.model(self.phi(state))
        chosen = [scores[self.all_actions.index(a)] for a in self.actions(state)]
        return torch.softmax(torch.stack(chosen), dim=0)

    def get_action(self, state):
        actions = self.actions(state)
        probabilities = self.pi(state).detach().tolist()
        u = self.rng.random()
        for a, p in zip(actions, probabilities):
            u -= p
            if u < 0:
                return a
        return actions[-1]

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        self.rollout.append((state, action, reward))
        if is_end:
            rewards = [r for _, _, r in self.rollout]
            utility = sum(r * self.discount ** i for i, r in enumerate(rewards))
            terms = [torch.log(self.pi(s)[self.actions(s).index(a)]) for s, a, _ in self.rollout]
            loss = -(utility * sum(terms))
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            self.rollout = []
"""

# torch.distributions.Categorical for log pi; the utility as a dot product of tensors; the
# sample index from self.rng.choices over positions.
DISTRIBUTIONS_STUDENT = """from torch.distributions import Categorical


class Reinforce(LinearSoftmaxAgent):
    def _dist(self, state):
        logits = self.model(self.phi(state))
        rows = [self.all_actions.index(a) for a in self.actions(state)]
        return Categorical(logits=logits[rows])

    def pi(self, state):
        return self._dist(state).probs

    def get_action(self, state):
        weights = self.pi(state).detach().tolist()
        position = self.rng.choices(range(len(weights)), weights=weights)[0]
        return self.actions(state)[position]

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        self.rollout.append((state, action, reward))
        if not is_end:
            return
        rewards = torch.tensor([float(r) for _, _, r in self.rollout], dtype=torch.float64)
        discounts = torch.tensor([float(self.discount) ** t for t in range(len(self.rollout))], dtype=torch.float64)
        utility = float((rewards * discounts).sum())
        log_probs = torch.stack([self._dist(s).log_prob(torch.tensor(self.actions(s).index(a)))
                                 for s, a, _ in self.rollout])
        self.optimizer.zero_grad()
        (-utility * log_probs.sum()).backward()
        self.optimizer.step()
        self.rollout = []
"""

# The whole rollout in one batch: the features stacked, invalid logits masked with -inf
# row by row, log_softmax, the chosen entries gathered; a two-way draw by comparison.
BATCHED_STUDENT = """class Reinforce(LinearSoftmaxAgent):
    def _mask(self, state):
        valid = set(self.actions(state))
        return torch.tensor([a not in valid for a in self.all_actions])

    def pi(self, state):
        logits = self.model(self.phi(state)).masked_fill(self._mask(state), float("-inf"))
        full = torch.softmax(logits, dim=0)
        return full[[self.all_actions.index(a) for a in self.actions(state)]]

    def get_action(self, state):
        actions = self.actions(state)
        if len(actions) == 1:
            return actions[0]
        p = self.pi(state).detach()
        u = self.rng.random()
        return actions[0] if u < float(p[0]) else actions[1]

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        self.rollout.append((state, action, reward))
        if not is_end:
            return
        states = [s for s, _, _ in self.rollout]
        features = torch.stack([self.phi(s) for s in states])
        masks = torch.stack([self._mask(s) for s in states])
        logp = torch.log_softmax(self.model(features).masked_fill(masks, float("-inf")), dim=1)
        taken = torch.tensor([self.all_actions.index(a) for _, a, _ in self.rollout])
        chosen = logp.gather(1, taken.unsqueeze(1)).squeeze(1)
        utility = sum(self.discount ** t * r for t, (_, _, r) in enumerate(self.rollout))
        self.optimizer.zero_grad()
        loss = -utility * chosen.sum()
        loss.backward()
        self.optimizer.step()
        self.rollout = []
"""

# The action handed back as numpy's string (an element of a numpy array of the actions):
# equal to the valid action, which is all the spec asks.
NUMPY_STRING_STUDENT = """import numpy as np


class Reinforce(LinearSoftmaxAgent):
    def pi(self, state):
        logits = self.model(self.phi(state))
        return torch.softmax(logits[[self.all_actions.index(a) for a in self.actions(state)]], dim=0)

    def get_action(self, state):
        names = np.array(self.actions(state))
        with torch.no_grad():
            index = torch.multinomial(self.pi(state), 1, generator=self.generator).item()
        return names[index]

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        self.rollout.append((state, action, reward))
        if is_end:
            utility = sum(self.discount ** t * r for t, (_, _, r) in enumerate(self.rollout))
            loss = -utility * sum(torch.log(self.pi(s)[self.actions(s).index(a)]) for s, a, _ in self.rollout)
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            self.rollout = []
"""

VARIANTS += [
    Submission("numpy_student", edits=[replace_answer(ANSWER, NUMPY_STUDENT)]),
    Submission("logsumexp_student", edits=[replace_answer(ANSWER, LOGSUMEXP_STUDENT)]),
    Submission("plain_python_student", edits=[replace_answer(ANSWER, PLAIN_PYTHON_STUDENT)]),
    Submission("distributions_student", edits=[replace_answer(ANSWER, DISTRIBUTIONS_STUDENT)]),
    Submission("batched_student", edits=[replace_answer(ANSWER, BATCHED_STUDENT)]),
    Submission("numpy_string_student", edits=[replace_answer(ANSWER, NUMPY_STRING_STUDENT)]),
]

# --- More students: one bug each, as students make them -----------------------------

LOG_PI = "torch.log(self.pi(step_state)[self.actions(step_state).index(step_action)])"
MUTANTS += [
    # log_softmax over every action (unmasked), indexed by the valid actions' order.
    Mutant(
        "log pi from an unmasked log_softmax",
        (
            Edit(
                ANSWER,
                LOG_PI,
                "torch.log_softmax(self.model(self.phi(step_state)), dim=0)"
                "[self.actions(step_state).index(step_action)]",
            ),
        ),
        ("feedback",),
    ),
    # gamma^t with t counted from 1.
    Mutant(
        "discount powers from 1",
        (Edit(ANSWER, "sum(self.discount ** t * step_reward", "sum(self.discount ** (t + 1) * step_reward"),),
        ("feedback",),
    ),
    # Each step weighted by its reward-to-go instead of the whole rollout's utility.
    Mutant(
        "rewards-to-go instead of the utility",
        (
            Edit(
                ANSWER,
                "loss = -utility * torch.stack(log_probabilities).sum()",
                "to_go = [sum(self.discount ** k * r for k, (_, _, r) in enumerate(self.rollout[t:]))\n"
                "                 for t in range(len(self.rollout))]\n"
                "        loss = -sum(g * lp for g, lp in zip(to_go, log_probabilities))",
            ),
        ),
        ("feedback",),
    ),
    # zero_grad forgotten: the gradients of every earlier rollout are added again.
    Mutant("gradients never cleared", (Edit(ANSWER, "        self.optimizer.zero_grad()\n", ""),), ("feedback",)),
    # The comparison the wrong way round: walk when u >= p(walk).
    Mutant(
        "two-way draw with the comparison reversed",
        (
            Edit(
                ANSWER,
                SAMPLE,
                "actions = self.actions(state)\n"
                "        if len(actions) == 1:\n"
                "            return actions[0]\n"
                "        return actions[0] if self.rng.random() >= probabilities[0] else actions[1]",
            ),
        ),
        ("sampling",),
    ),
    # The mean of the log probabilities instead of their sum.
    Mutant(
        "mean instead of sum of the log probabilities",
        (
            Edit(
                ANSWER,
                "loss = -utility * torch.stack(log_probabilities).sum()",
                "loss = -utility * torch.stack(log_probabilities).mean()",
            ),
        ),
        ("feedback",),
    ),
    # A fresh generator seeded the same way at every call: the same draw every time.
    Mutant(
        "a new generator at every call",
        (
            Edit(
                ANSWER,
                SAMPLE,
                "return self.actions(state)[int(torch.multinomial(torch.tensor(probabilities), 1, "
                "generator=torch.Generator().manual_seed(0)))]",
            ),
        ),
        ("sampling",),
    ),
]
