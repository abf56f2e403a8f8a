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
    Mutant(
        "exploring with probability 1 - epsilon",
        (Edit(EPS, "if self.rng.random() < self.epsilon:", "if self.rng.random() < 1 - self.epsilon:"),),
        ("epsilon_greedy",),
    ),
    Mutant(
        "greedy over every action, valid or not",
        (Edit(EPS, "return max(self.actions(state), key=", "return max(self.action_names, key="),),
        ("epsilon_greedy",),
    ),
    Mutant(
        "exploring among every action, valid or not",
        (Edit(EPS, "return self.rng.choice(self.actions(state))", "return self.rng.choice(self.action_names)"),),
        ("epsilon_greedy",),
    ),
    Mutant(
        "greedy taking the lowest Q",
        (Edit(EPS, "return max(self.actions(state), key=", "return min(self.actions(state), key="),),
        ("epsilon_greedy",),
    ),
    Mutant(
        "gradient through the target",
        (
            Edit(
                UPDATE,
                BOOTSTRAP,
                "            target = reward + self.discount * self.Q(next_state, self.pi(next_state))\n",
            ),
        ),
        ("update",),
    ),
    Mutant(
        "wrong sign of the update",
        (Edit(UPDATE, "loss = 0.5 * (prediction - target) ** 2", "loss = -0.5 * (prediction - target) ** 2"),),
        ("update",),
    ),
    Mutant(
        "target using Q(s, a) instead of the next state",
        (Edit(UPDATE, "self.Q(next_state, self.pi(next_state))", "self.Q(state, action)"),),
        ("update",),
    ),
    Mutant(
        "no special case at the end state",
        (
            Edit(
                UPDATE,
                "target = torch.tensor(float(reward))",
                "target = reward + self.discount * max(self.q_value(next_state, a) for a in self.action_names)",
            ),
        ),
        ("update",),
    ),
    Mutant(
        "bootstrapping through pi at the end state",
        (Edit(UPDATE, "        if is_end:\n", "        if False:\n"),),
        ("update",),
    ),
    Mutant("gradients never cleared", (Edit(UPDATE, "        self.optimizer.zero_grad()\n", ""),), ("update",)),
    Mutant(
        "target from the exploring action (SARSA-like)",
        (Edit(UPDATE, "self.Q(next_state, self.pi(next_state))", "self.Q(next_state, self.get_action(next_state))"),),
        ("update",),
    ),
    Mutant(
        "no discount",
        (Edit(UPDATE, "target = reward + self.discount * self.Q(", "target = reward + self.Q("),),
        ("update",),
    ),
    Mutant(
        "squared loss without the one half",
        (Edit(UPDATE, "loss = 0.5 * (prediction - target) ** 2", "loss = (prediction - target) ** 2"),),
        ("update",),
    ),
    # Issue 14: the spec's rules that the hidden tests did not check.
    Mutant(
        "exploring with the random module's generator",
        (
            Edit(EPS, "if self.rng.random() < self.epsilon:", "if random.random() < self.epsilon:"),
            Edit(EPS, "return self.rng.choice(self.actions(state))", "return random.choice(self.actions(state))"),
        ),
        ("epsilon_greedy",),
    ),
    Mutant(
        "exploring with torch's global generator",
        (
            Edit(EPS, "if self.rng.random() < self.epsilon:", "if float(torch.rand(())) < self.epsilon:"),
            Edit(
                EPS,
                "return self.rng.choice(self.actions(state))",
                "return self.actions(state)[int(torch.randint(len(self.actions(state)), ()))]",
            ),
        ),
        ("epsilon_greedy",),
    ),
    Mutant(
        "greedy among the notebook's mdp.actions",
        (Edit(EPS, "return max(self.actions(state), key=", "return max(mdp.actions(state), key="),),
        ("epsilon_greedy",),
    ),
    Mutant(
        "exploring among the notebook's mdp.actions",
        (Edit(EPS, "return self.rng.choice(self.actions(state))", "return self.rng.choice(mdp.actions(state))"),),
        ("epsilon_greedy",),
    ),
    Mutant(
        "target maximised over the notebook's mdp.actions",
        (
            Edit(
                UPDATE,
                "self.Q(next_state, self.pi(next_state))",
                "max(self.Q(next_state, a) for a in mdp.actions(next_state))",
            ),
        ),
        ("update",),
    ),
    Mutant(
        "the end of a rollout read from the notebook's mdp",
        (Edit(UPDATE, "        if is_end:\n", "        if mdp.is_end(next_state):\n"),),
        ("update",),
    ),
    Mutant(
        "acting by a hard-coded pi* of the course's tram",
        (
            Edit(
                UPDATE,
                "    def incorporate_feedback(",
                "    def pi(self, state):\n        return optimal.policy[state]\n\n    def incorporate_feedback(",
            ),
        ),
        ("learning",),
    ),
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
VARIANT_UPDATE = """import torch.nn.functional as F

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
"""


# A correct agent written another way: A batched forward pass, other random calls, the target from .item(),
# the loss from torch.nn.functional.
VARIANT = Submission("variant", edits=[replace_answer(EPS, VARIANT_EPS), replace_answer(UPDATE, VARIANT_UPDATE)])

# Issue 14: a correct agent whose actions are numpy strings (it indexes an array of the
# valid actions): the spec asks for a valid action, and a numpy str holding its name is one.
NUMPY_NAMES_EPS = """import numpy as np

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
"""
NUMPY_NAMES = Submission("numpy_names", edits=[replace_answer(EPS, NUMPY_NAMES_EPS)])

# Every correct agent written another way: each must get full marks under every seed.
VARIANTS = [VARIANT, NUMPY_NAMES]


# --- Written afterwards, as other students would, to measure the hidden tests ---------

# A student who loops by hand and keeps the target a float.
LOOPS_EPS = """class EpsilonGreedyQ(ParameterizedQ):
    def pi(self, state):
        best_action, best_value = None, None
        for action in self.actions(state):
            value = self.q_value(state, action)
            if best_value is None or value > best_value:
                best_action, best_value = action, value
        return best_action

    def get_action(self, state):
        if self.rng.random() < self.epsilon:
            return self.rng.choice(self.actions(state))
        return self.pi(state)

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        pass
"""
LOOPS_UPDATE = """class ParameterizedQLearning(EpsilonGreedyQ):
    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        target = float(reward)
        if not is_end:
            target += self.discount * max(self.q_value(next_state, a) for a in self.actions(next_state))
        self.optimizer.zero_grad()
        error = self.Q(state, action) - target
        loss = 0.5 * error * error
        loss.backward()
        self.optimizer.step()
"""

# A student who reads the weights as a numpy array and indexes the features by hand.
NUMPY_WEIGHTS_EPS = """import numpy as np

class EpsilonGreedyQ(ParameterizedQ):
    def q_row(self, state, actions):
        w = self.model.weight.detach().numpy()[0]
        b = self.model.bias.detach().numpy()[0]
        idx = [(state - 1) * len(self.action_names) + self.action_names.index(a) for a in actions]
        return w[idx] + b

    def pi(self, state):
        actions = self.actions(state)
        return actions[int(np.argmax(self.q_row(state, actions)))]

    def get_action(self, state):
        actions = self.actions(state)
        if self.rng.random() >= self.epsilon:
            return self.pi(state)
        return actions[self.rng.randint(0, len(actions) - 1)]

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        pass
"""
NUMPY_WEIGHTS_UPDATE = """class ParameterizedQLearning(EpsilonGreedyQ):
    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        if is_end:
            target = reward
        else:
            target = reward + self.discount * float(np.max(self.q_row(next_state, self.actions(next_state))))
        loss_fn = torch.nn.MSELoss(reduction="sum")
        loss = 0.5 * loss_fn(self.Q(state, action), torch.tensor(target, dtype=torch.float32))
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
"""

# A student who draws the random action before the coin, and stacks the next Q-values.
ACTION_FIRST_EPS = """class EpsilonGreedyQ(ParameterizedQ):
    def pi(self, state):
        return sorted(self.actions(state), key=lambda a: self.q_value(state, a), reverse=True)[0]

    def get_action(self, state):
        candidate = self.rng.choice(self.actions(state))
        explore = self.rng.random() < self.epsilon
        return candidate if explore else self.pi(state)

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        return
"""
ACTION_FIRST_UPDATE = """class ParameterizedQLearning(EpsilonGreedyQ):
    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        if is_end:
            target = torch.tensor(reward, dtype=torch.float32)
        else:
            nexts = torch.stack([self.Q(next_state, a) for a in self.actions(next_state)])
            target = (reward + self.discount * nexts.max()).detach()
        loss = 0.5 * torch.square(self.Q(state, action) - target)
        self.model.zero_grad()
        loss.backward()
        self.optimizer.step()
"""

# A student who reuses one uniform draw for both the coin and the action.
ONE_DRAW_EPS = """class EpsilonGreedyQ(ParameterizedQ):
    def pi(self, state):
        q = {a: self.q_value(state, a) for a in self.actions(state)}
        return max(q, key=q.get)

    def get_action(self, state):
        u = self.rng.random()
        if u < self.epsilon:
            actions = self.actions(state)
            return actions[int(u / self.epsilon * len(actions))]
        return self.pi(state)

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        pass
"""
ONE_DRAW_UPDATE = """class ParameterizedQLearning(EpsilonGreedyQ):
    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        with torch.no_grad():
            bootstrap = 0.0 if is_end else self.Q(next_state, self.pi(next_state)).item()
        prediction = self.model(self.phi(state, action).unsqueeze(0)).squeeze()
        loss = (prediction - (reward + self.discount * bootstrap)) ** 2 / 2
        self.optimizer.zero_grad(set_to_none=False)
        loss.backward()
        self.optimizer.step()
"""

# A student who batches the features of every valid action through the model at once.
BATCHED_EPS = """class EpsilonGreedyQ(ParameterizedQ):
    def all_q(self, state):
        actions = self.actions(state)
        with torch.no_grad():
            q = self.model(torch.stack([self.phi(state, a) for a in actions])).flatten()
        return actions, q

    def pi(self, state):
        actions, q = self.all_q(state)
        return actions[q.argmax().item()]

    def get_action(self, state):
        if self.rng.uniform(0, 1) <= self.epsilon:
            return self.rng.sample(self.actions(state), 1)[0]
        return self.pi(state)

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        pass
"""
BATCHED_UPDATE = """class ParameterizedQLearning(EpsilonGreedyQ):
    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        target = torch.tensor([float(reward)])
        if not is_end:
            _, q_next = self.all_q(next_state)
            target = target + self.discount * q_next.max()
        prediction = self.model(self.phi(state, action))
        loss = torch.nn.functional.mse_loss(prediction, target, reduction="sum") * 0.5
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
"""

# A student who explores with a random index from self.rng.randrange and writes the
# tabular update into the loss's gradient by hand through the optimizer.
INDEX_EPS = """class EpsilonGreedyQ(ParameterizedQ):
    def pi(self, state):
        values = [(self.q_value(state, a), i, a) for i, a in enumerate(self.actions(state))]
        return max(values)[2]

    def get_action(self, state):
        actions = list(self.actions(state))
        if self.rng.random() < self.epsilon:
            return actions[self.rng.randrange(len(actions))]
        return self.pi(state)

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        pass
"""
INDEX_UPDATE = """class ParameterizedQLearning(EpsilonGreedyQ):
    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        with torch.no_grad():
            target = reward if is_end else reward + self.discount * self.q_value(next_state, self.pi(next_state))
        self.optimizer.zero_grad()
        prediction = self.Q(state, action)
        (prediction - target).backward(gradient=(prediction - target).detach())
        self.optimizer.step()
"""

NEW_VARIANTS = [
    Submission("loops_and_floats", edits=[replace_answer(EPS, LOOPS_EPS), replace_answer(UPDATE, LOOPS_UPDATE)]),
    Submission(
        "numpy_weights", edits=[replace_answer(EPS, NUMPY_WEIGHTS_EPS), replace_answer(UPDATE, NUMPY_WEIGHTS_UPDATE)]
    ),
    Submission(
        "action_before_coin", edits=[replace_answer(EPS, ACTION_FIRST_EPS), replace_answer(UPDATE, ACTION_FIRST_UPDATE)]
    ),
    Submission("one_draw", edits=[replace_answer(EPS, ONE_DRAW_EPS), replace_answer(UPDATE, ONE_DRAW_UPDATE)]),
    Submission("batched_features", edits=[replace_answer(EPS, BATCHED_EPS), replace_answer(UPDATE, BATCHED_UPDATE)]),
    Submission(
        "index_and_gradient_by_hand", edits=[replace_answer(EPS, INDEX_EPS), replace_answer(UPDATE, INDEX_UPDATE)]
    ),
]

NEW_MUTANTS = [
    Mutant(
        "exploring among the other actions only",
        (
            Edit(
                EPS,
                "return self.rng.choice(self.actions(state))",
                "others = [a for a in self.actions(state) if a != self.pi(state)]\n"
                "            return self.rng.choice(others or self.actions(state))",
            ),
        ),
        ("epsilon_greedy",),
    ),
    Mutant(
        "exploring with numpy's global generator",
        (
            Edit(EPS, "if self.rng.random() < self.epsilon:", "if __import__('numpy').random.rand() < self.epsilon:"),
            Edit(
                EPS,
                "return self.rng.choice(self.actions(state))",
                "return __import__('numpy').random.choice(self.actions(state))",
            ),
        ),
        ("epsilon_greedy",),
    ),
    Mutant(
        "epsilon decaying at every choice",
        (
            Edit(
                EPS,
                "if self.rng.random() < self.epsilon:",
                "self.epsilon *= 0.999\n        if self.rng.random() < self.epsilon:",
            ),
        ),
        ("epsilon_greedy",),
    ),
    Mutant(
        "target bootstrapping from the weight without the bias",
        (
            Edit(
                UPDATE,
                "target = reward + self.discount * self.Q(next_state, self.pi(next_state))",
                "nxt = self.pi(next_state)\n"
                "                target = reward + self.discount * self.model.weight[0, (next_state - 1) * 2"
                " + self.action_names.index(nxt)]",
            ),
        ),
        ("update",),
    ),
    Mutant(
        "gradients cleared after backward",
        (
            Edit(
                UPDATE,
                "        self.optimizer.zero_grad()\n        loss.backward()\n",
                "        loss.backward()\n        self.optimizer.zero_grad()\n",
            ),
        ),
        ("update",),
    ),
    Mutant(
        "discounting the reward too",
        (
            Edit(
                UPDATE,
                "target = reward + self.discount * self.Q(next_state, self.pi(next_state))",
                "target = self.discount * (reward + self.Q(next_state, self.pi(next_state)))",
            ),
        ),
        ("update",),
    ),
    Mutant(
        "learning rate also in the loss",
        (
            Edit(
                UPDATE,
                "loss = 0.5 * (prediction - target) ** 2",
                "loss = 0.5 * self.learning_rate * (prediction - target) ** 2",
            ),
        ),
        ("update",),
    ),
    Mutant(
        "Huber loss instead of the squared loss",
        (
            Edit(
                UPDATE,
                "loss = 0.5 * (prediction - target) ** 2",
                "loss = torch.nn.functional.smooth_l1_loss(prediction, target)",
            ),
        ),
        ("update",),
    ),
]

# A second batch, written after the first was graded (before anything was mended).
# A student who skips the coin where it cannot matter, and draws the random action from a
# torch generator seeded, once, from self.rng.
TORCH_GENERATOR_EPS = """class EpsilonGreedyQ(ParameterizedQ):
    def pi(self, state):
        actions = self.actions(state)
        values = torch.tensor([self.q_value(state, a) for a in actions])
        return actions[int(values.argmax())]

    def get_action(self, state):
        if not hasattr(self, "generator"):
            self.generator = torch.Generator().manual_seed(self.rng.randrange(2**31))
        explore = self.epsilon >= 1 or (self.epsilon > 0 and self.rng.random() < self.epsilon)
        if explore:
            actions = self.actions(state)
            return actions[int(torch.randint(len(actions), (), generator=self.generator))]
        return self.pi(state)

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        pass
"""
# A student who writes the update as the tabular rule, through the gradient of a loss on
# the temporal-difference error, with the target from a copy of the parameters.
TD_COPY_UPDATE = """class ParameterizedQLearning(EpsilonGreedyQ):
    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        weight = self.model.weight.detach().clone().flatten()
        bias = self.model.bias.detach().clone()
        target = torch.tensor(float(reward))
        if not is_end:
            rows = [(next_state - 1) * len(self.action_names) + self.action_names.index(a)
                    for a in self.actions(next_state)]
            target = target + self.discount * (weight[rows] + bias).max()
        td_error = self.Q(state, action) - target
        self.optimizer.zero_grad()
        (0.5 * td_error.pow(2)).backward()
        self.optimizer.step()
"""
SECOND_VARIANTS = [
    Submission("torch_generator_from_rng", edits=[replace_answer(EPS, TORCH_GENERATOR_EPS)]),
    Submission("target_from_a_copy", edits=[replace_answer(UPDATE, TD_COPY_UPDATE)]),
]

SECOND_MUTANTS = [
    Mutant(
        "exploring with a fresh unseeded generator at every call",
        (Edit(EPS, "if self.rng.random() < self.epsilon:", "if random.Random().random() < self.epsilon:"),),
        ("epsilon_greedy",),
    ),
    Mutant(
        "exploring with a generator seeded by the state",
        (Edit(EPS, "if self.rng.random() < self.epsilon:", "if random.Random(state).random() < self.epsilon:"),),
        ("epsilon_greedy",),
    ),
    Mutant(
        "a Q-learner that never explores while it learns",
        (
            Edit(
                UPDATE,
                "    def incorporate_feedback(",
                "    def get_action(self, state):\n        return self.pi(state)\n\n    def incorporate_feedback(",
            ),
        ),
        ("learning",),
    ),
]

VARIANTS += NEW_VARIANTS + SECOND_VARIANTS
MUTANTS += NEW_MUTANTS + SECOND_MUTANTS


def mutant_submission(mutant: Mutant) -> Submission:
    name = "".join(c if c.isalnum() else "_" for c in mutant.name)
    return Submission(name, edits=list(mutant.edits))
