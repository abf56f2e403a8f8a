"""Submissions of ps2_function_approximation that the grader must judge right: classic
bugs (mutants), and a correct agent written another way."""

from __future__ import annotations

from notebook_edits import Edit, Mutant, Submission, replace_answer

ASSIGNMENT = "ps2_function_approximation"
ALL_PARTS = ("epsilon_greedy", "update", "learning")

# Two parts the regrading test grades twice.
REGRADE_PARTS = ("epsilon_greedy", "update")
# What the solution earns, all parts together.
TOTAL_POINTS = 10

EPS = "answer_epsilon_greedy"
UPDATE = "answer_update"

BOOTSTRAP = (
    "            with torch.no_grad():\n"
    "                target = reward + self.discount * self.Q(next_state, self.pi(next_state))\n"
)

MUTANTS = [
    Mutant("exploring with probability 1 - epsilon", (
        Edit(EPS, "if self.rng.random() < self.epsilon:", "if self.rng.random() < 1 - self.epsilon:"),),
        ("epsilon_greedy",)),
    Mutant("greedy over every action, valid or not", (
        Edit(EPS, "return max(self.actions(state), key=", "return max(self.action_names, key="),), ("epsilon_greedy",)),
    Mutant("exploring among every action, valid or not", (
        Edit(EPS, "return self.rng.choice(self.actions(state))", "return self.rng.choice(self.action_names)"),),
        ("epsilon_greedy",)),
    Mutant("greedy taking the lowest Q", (
        Edit(EPS, "return max(self.actions(state), key=", "return min(self.actions(state), key="),), ("epsilon_greedy",)),
    Mutant("gradient through the target", (
        Edit(UPDATE, BOOTSTRAP,
             "            target = reward + self.discount * self.Q(next_state, self.pi(next_state))\n"),), ("update",)),
    Mutant("wrong sign of the update", (
        Edit(UPDATE, "loss = 0.5 * (prediction - target) ** 2", "loss = -0.5 * (prediction - target) ** 2"),),
        ("update",)),
    Mutant("target using Q(s, a) instead of the next state", (
        Edit(UPDATE, "self.Q(next_state, self.pi(next_state))", "self.Q(state, action)"),), ("update",)),
    Mutant("no special case at the end state", (
        Edit(UPDATE, "target = torch.tensor(float(reward))",
             "target = reward + self.discount * max(self.q_value(next_state, a) for a in self.action_names)"),),
        ("update",)),
    Mutant("bootstrapping through pi at the end state", (
        Edit(UPDATE, "        if is_end:\n", "        if False:\n"),), ("update",)),
    Mutant("gradients never cleared", (
        Edit(UPDATE, "        self.optimizer.zero_grad()\n", ""),), ("update",)),
    Mutant("target from the exploring action (SARSA-like)", (
        Edit(UPDATE, "self.Q(next_state, self.pi(next_state))", "self.Q(next_state, self.get_action(next_state))"),),
        ("update",)),
    Mutant("no discount", (
        Edit(UPDATE, "target = reward + self.discount * self.Q(", "target = reward + self.Q("),), ("update",)),
    Mutant("squared loss without the one half", (
        Edit(UPDATE, "loss = 0.5 * (prediction - target) ** 2", "loss = (prediction - target) ** 2"),), ("update",)),
    # Issue 14: the spec's rules that the hidden tests did not check.
    Mutant("exploring with the random module's generator", (
        Edit(EPS, "if self.rng.random() < self.epsilon:", "if random.random() < self.epsilon:"),
        Edit(EPS, "return self.rng.choice(self.actions(state))", "return random.choice(self.actions(state))")),
        ("epsilon_greedy",)),
    Mutant("exploring with torch's global generator", (
        Edit(EPS, "if self.rng.random() < self.epsilon:", "if float(torch.rand(())) < self.epsilon:"),
        Edit(EPS, "return self.rng.choice(self.actions(state))",
             "return self.actions(state)[int(torch.randint(len(self.actions(state)), ()))]")),
        ("epsilon_greedy",)),
    Mutant("greedy among the notebook's mdp.actions", (
        Edit(EPS, "return max(self.actions(state), key=", "return max(mdp.actions(state), key="),), ("epsilon_greedy",)),
    Mutant("exploring among the notebook's mdp.actions", (
        Edit(EPS, "return self.rng.choice(self.actions(state))", "return self.rng.choice(mdp.actions(state))"),),
        ("epsilon_greedy",)),
    Mutant("target maximised over the notebook's mdp.actions", (
        Edit(UPDATE, "self.Q(next_state, self.pi(next_state))",
             "max(self.Q(next_state, a) for a in mdp.actions(next_state))"),), ("update",)),
    Mutant("the end of a rollout read from the notebook's mdp", (
        Edit(UPDATE, "        if is_end:\n", "        if mdp.is_end(next_state):\n"),), ("update",)),
    Mutant("acting by a hard-coded pi* of the course's tram", (
        Edit(UPDATE, "    def incorporate_feedback(",
             "    def pi(self, state):\n        return optimal.policy[state]\n\n    def incorporate_feedback("),),
        ("learning",)),
]

# A correct solution written differently: the Q-values of all valid actions from one
# batched forward pass, other random calls, the target as a float from .item(), the loss
# through torch.nn.functional, gradients cleared on the model. It must get full marks.
VARIANT_EPS = '''import numpy as np

class EpsilonGreedyQ(ParameterizedQ):
    def values(self, state):
        """The valid actions of state and their Q-values, from one forward pass."""
        actions = tuple(self.actions(state))
        features = torch.stack([self.phi(state, a) for a in actions])
        with torch.no_grad():
            return actions, self.model(features).reshape(-1)

    def pi(self, state):
        actions, values = self.values(state)
        return actions[int(torch.argmax(values))]

    def get_action(self, state):
        explore = self.rng.uniform(0.0, 1.0) < self.epsilon
        if explore:
            actions = list(self.actions(state))
            return actions[self.rng.randrange(len(actions))]
        return self.pi(state)

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        return None
'''
VARIANT_UPDATE = '''import torch.nn.functional as F

class ParameterizedQLearning(EpsilonGreedyQ):
    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        future = 0.0
        if not is_end:
            _, values = self.values(next_state)
            future = values.max().item()
        target = torch.full((1,), reward + self.discount * future)
        prediction = self.model(self.phi(state, action))
        loss = F.mse_loss(prediction, target) / 2
        self.model.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
'''



# A correct agent written another way: A batched forward pass, other random calls, the target from .item(), the loss from torch.nn.functional.
VARIANT = Submission("variant", edits=[replace_answer(EPS, VARIANT_EPS), replace_answer(UPDATE, VARIANT_UPDATE)])

# Issue 14: a correct agent whose actions are numpy strings (it indexes an array of the
# valid actions): the spec asks for a valid action, and a numpy str holding its name is one.
NUMPY_NAMES_EPS = '''import numpy as np

class EpsilonGreedyQ(ParameterizedQ):
    def pi(self, state):
        names = np.array(self.actions(state))
        return names[np.argmax([self.q_value(state, a) for a in names])]

    def get_action(self, state):
        if self.rng.random() < self.epsilon:
            names = np.array(self.actions(state))
            return names[self.rng.randrange(len(names))]
        return self.pi(state)

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        pass
'''
NUMPY_NAMES = Submission("numpy_names", edits=[replace_answer(EPS, NUMPY_NAMES_EPS)])

# Every correct agent written another way: each must get full marks under every seed.
VARIANTS = [VARIANT, NUMPY_NAMES]


def mutant_submission(mutant: Mutant) -> Submission:
    name = "".join(c if c.isalnum() else "_" for c in mutant.name)
    return Submission(name, edits=list(mutant.edits))
