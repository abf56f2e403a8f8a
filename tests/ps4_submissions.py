"""Submissions of ps4_control_variates that the grader must judge right: classic bugs
(mutants) and a correct solution written another way."""

from __future__ import annotations

from notebook_edits import Edit, Mutant, Submission, find_cell, replace_answer

ASSIGNMENT = "ps4_control_variates"

EST = "answer_estimators"
CV = "answer_control_variate"
PI = "answer_softmax_policy"
RB = "answer_reinforce_baseline"
AC = "answer_actor_critic"

ALL_PARTS = ("estimators", "control_variate", "softmax_policy", "reinforce_baseline", "actor_critic", "learning")

# Two parts the regrading test grades twice.
REGRADE_PARTS = ("estimators", "softmax_policy")
# What the solution earns, all parts together.
TOTAL_POINTS = 13

MUTANTS = [
    # --- estimators: the lecture's two bugs and two more
    Mutant(
        "unnormalised probabilities",
        (Edit(EST, "u = rng.random() * sum(weights)", "u = rng.random()"),),
        ("estimators", "control_variate"),
    ),
    Mutant(
        "true mean without normalising the weights",
        (
            Edit(
                EST,
                "return sum(w * x for w, x in zip(weights, points)) / total",
                "return sum(w * x for w, x in zip(weights, points))",
            ),
        ),
        ("estimators",),
    ),
    Mutant(
        "the pair sampled without replacement",
        (
            Edit(
                EST,
                "    first = points[sample_index(weights, rng)]\n    second = points[sample_index(weights, rng)]\n",
                "    i = j = sample_index(weights, rng)\n    while j == i:\n        j = sample_index(weights, rng)\n"
                "    first, second = points[i], points[j]\n",
            ),
        ),
        ("estimators",),
    ),
    Mutant(
        "noise with standard deviation 2", (Edit(EST, "rng.gauss(0.0, 1.0)", "rng.gauss(0.0, 2.0)"),), ("estimators",)
    ),
    Mutant(
        "control variate without its mean",
        (Edit(CV, "return points[i] - (offsets[i] - true_mean(offsets, weights))", "return points[i] - offsets[i]"),),
        ("control_variate",),
    ),
    Mutant(
        "control variate added instead of subtracted",
        (
            Edit(
                CV,
                "return points[i] - (offsets[i] - true_mean(offsets, weights))",
                "return points[i] + (offsets[i] - true_mean(offsets, weights))",
            ),
        ),
        ("control_variate",),
    ),
    # --- the policy
    Mutant(
        "argmax instead of sampling",
        (
            Edit(
                PI,
                "index = int(torch.multinomial(probabilities, 1, generator=self.generator))",
                "index = int(torch.argmax(probabilities))",
            ),
        ),
        ("softmax_policy",),
    ),
    Mutant(
        "softmax over every action, valid or not",
        (Edit(PI, "return torch.softmax(logits[indices], dim=0)", "return torch.softmax(logits, dim=0)"),),
        ("softmax_policy",),
    ),
    # --- REINFORCE with a baseline
    Mutant(
        "no utility weighting",
        (
            Edit(
                RB,
                "policy_loss = policy_loss - self.discount ** t * advantage * log_probability",
                "policy_loss = policy_loss - log_probability",
            ),
        ),
        ("reinforce_baseline",),
    ),
    Mutant(
        "REINFORCE loss with the wrong sign",
        (
            Edit(
                RB,
                "policy_loss = policy_loss - self.discount ** t * advantage * log_probability",
                "policy_loss = policy_loss + self.discount ** t * advantage * log_probability",
            ),
        ),
        ("reinforce_baseline", "learning"),
    ),
    Mutant(
        "full return instead of rewards-to-go",
        (Edit(RB, "advantage = to_go - value.detach()", "advantage = returns[0] - value.detach()"),),
        ("reinforce_baseline",),
    ),
    Mutant(
        "action-dependent baseline V(next state)",
        (
            Edit(
                RB,
                "self.rollout.append((state, action, reward))",
                "self.rollout.append((state, action, reward, next_state))",
            ),
            Edit(
                RB,
                "for _, _, step_reward in reversed(self.rollout):",
                "for _, _, step_reward, _ in reversed(self.rollout):",
            ),
            Edit(
                RB,
                "for t, ((step_state, step_action, _), to_go)",
                "for t, ((step_state, step_action, _, step_next), to_go)",
            ),
            Edit(RB, "advantage = to_go - value.detach()", "advantage = to_go - self.state_value(step_next).detach()"),
        ),
        ("reinforce_baseline",),
    ),
    Mutant(
        "baseline not detached in the policy loss",
        (Edit(RB, "advantage = to_go - value.detach()", "advantage = to_go - value"),),
        ("reinforce_baseline",),
    ),
    Mutant(
        "REINFORCE rollout not reset",
        (Edit(RB, "        self.rollout = []\n        ### END SOLUTION", "        ### END SOLUTION"),),
        ("reinforce_baseline",),
    ),
    Mutant(
        "REINFORCE without the factor gamma^t",
        (
            Edit(
                RB,
                "policy_loss = policy_loss - self.discount ** t * advantage * log_probability",
                "policy_loss = policy_loss - advantage * log_probability",
            ),
        ),
        ("reinforce_baseline",),
    ),
    # --- the actor-critic
    Mutant(
        "critic target not detached",
        (
            Edit(
                AC,
                "target = reward + self.discount * self.state_value(next_state).detach()",
                "target = reward + self.discount * self.state_value(next_state)",
            ),
        ),
        ("actor_critic",),
    ),
    Mutant(
        "TD error not detached in the policy loss",
        (
            Edit(
                AC,
                "policy_loss = -self.step_weight * delta.detach() * log_probability",
                "policy_loss = -self.step_weight * delta * log_probability",
            ),
        ),
        ("actor_critic",),
    ),
    Mutant(
        "critic bootstrapping from the end state",
        (
            Edit(
                AC,
                "        if is_end:\n            target = torch.tensor(reward)\n        else:\n",
                "        if True:\n",
            ),
        ),
        ("actor_critic",),
    ),
    Mutant(
        "actor-critic step weight not reset between rollouts",
        (
            Edit(
                AC,
                "self.step_weight = 1.0 if is_end else self.step_weight * self.discount",
                "self.step_weight = self.step_weight * self.discount",
            ),
        ),
        ("actor_critic",),
    ),
    Mutant(
        "actor-critic loss with the wrong sign",
        (
            Edit(
                AC,
                "policy_loss = -self.step_weight * delta.detach() * log_probability",
                "policy_loss = self.step_weight * delta.detach() * log_probability",
            ),
        ),
        ("actor_critic", "learning"),
    ),
    # --- issue #14: bugs the hidden tests used to let through, under some seeds or all
    Mutant(
        "noise uniform between -1 and 1", (Edit(EST, "rng.gauss(0.0, 1.0)", "rng.uniform(-1.0, 1.0)"),), ("estimators",)
    ),
    Mutant(
        "noise with standard deviation 0.5", (Edit(EST, "rng.gauss(0.0, 1.0)", "rng.gauss(0.0, 0.5)"),), ("estimators",)
    ),
    Mutant(
        "sample_index drawing from the global random",
        (Edit(EST, "u = rng.random() * sum(weights)", "u = random.random() * sum(weights)"),),
        ("estimators", "control_variate"),
    ),
    Mutant(
        "pi taking the first len(valid) logits",
        (
            Edit(
                PI, "return torch.softmax(logits[indices], dim=0)", "return torch.softmax(logits[:len(indices)], dim=0)"
            ),
        ),
        ("softmax_policy", "reinforce_baseline", "actor_critic"),
    ),
    Mutant(
        "pi reading the global mdp of the notebook",
        (
            Edit(
                PI,
                "indices = [self.all_actions.index(a) for a in self.actions(state)]",
                "indices = [self.all_actions.index(a) for a in mdp.actions(state)]",
            ),
        ),
        ("softmax_policy", "reinforce_baseline", "actor_critic"),
    ),
    Mutant(
        "get_action with the global torch generator",
        (
            Edit(
                PI,
                "torch.multinomial(probabilities, 1, generator=self.generator)",
                "torch.multinomial(probabilities, 1)",
            ),
        ),
        ("softmax_policy",),
    ),
    Mutant(
        "acting by the pi star of the course tram",
        (
            Edit(
                PI,
                "        index = int(torch.multinomial(probabilities, 1, generator=self.generator))\n"
                "        return self.actions(state)[index]\n",
                "        return optimal.policy[state]\n",
            ),
        ),
        ("softmax_policy", "learning"),
    ),
]

# A correct solution written differently: other random calls (choices, normalvariate,
# inverse-CDF sampling with self.rng), numpy, masked logits, vectorised losses, one
# backward pass per loss, torch.no_grad targets. It must get full marks.
VARIANT_EST = """import numpy as np

def true_mean(points, weights):
    p = np.asarray(weights, dtype=float)
    return float(np.dot(p / p.sum(), np.asarray(points, dtype=float)))


def sample_index(weights, rng):
    return rng.choices(range(len(weights)), weights=weights)[0]


def single_sample(points, weights, rng):
    (i,) = rng.choices(range(len(points)), weights=weights, k=1)
    return points[i]


def two_sample_mean(points, weights, rng):
    pair = rng.choices(points, weights=weights, k=2)
    return sum(pair) / 2


def noisy_sample(points, weights, rng):
    value = single_sample(points, weights, rng)
    return value + rng.normalvariate(0, 1)
"""
VARIANT_CV = """def control_variate_sample(points, weights, offsets, rng):
    total = sum(weights)
    offset_mean = 0.0
    for w, c in zip(weights, offsets):
        offset_mean += c * (w / total)
    i = sample_index(weights, rng)
    return points[i] - offsets[i] + offset_mean
"""
VARIANT_PI = """class SoftmaxPolicy(PolicyGradientAgent):
    def pi(self, state):
        valid = self.actions(state)
        mask = torch.tensor([0.0 if a in valid else -math.inf for a in self.all_actions])
        probabilities = torch.softmax(self.policy(self.phi(state)) + mask, dim=0)
        return probabilities[[self.all_actions.index(a) for a in valid]]

    def get_action(self, state):
        valid = self.actions(state)
        probabilities = self.pi(state).detach().tolist()
        u, running = self.rng.random(), 0.0
        for action, p in zip(valid, probabilities):
            running += p
            if u < running:
                return action
        return valid[-1]

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        pass
"""
VARIANT_RB = """class ReinforceWithBaseline(SoftmaxPolicy):
    def __init__(self, actions, states, all_actions=("walk", "tram"), discount=1.0, learning_rate=0.1,
                 value_learning_rate=0.1, seed=0):
        super().__init__(actions, states, all_actions, discount, learning_rate, value_learning_rate, seed)
        self.rollout = []

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        self.rollout.append((state, action, reward))
        if not is_end:
            return
        T = len(self.rollout)
        rewards = torch.tensor([r for _, _, r in self.rollout], dtype=torch.float64)
        powers = self.discount ** torch.arange(T, dtype=torch.float64)
        # G_t = sum_k gamma^(k - t) r_k for k >= t
        returns = torch.stack([(rewards[t:] * powers[:T - t]).sum() for t in range(T)]).float()
        values = torch.stack([self.state_value(s) for s, _, _ in self.rollout])
        log_pi = torch.stack([torch.log(self.pi(s)[self.actions(s).index(a)]) for s, a, _ in self.rollout])
        advantages = (returns - values).detach()
        self.policy_optimizer.zero_grad()
        (-(powers.float() * advantages * log_pi).sum()).backward()
        self.policy_optimizer.step()
        self.value_optimizer.zero_grad()
        (((returns - values) ** 2).sum() / 2).backward()
        self.value_optimizer.step()
        self.rollout.clear()
"""
VARIANT_AC = """class ActorCritic(SoftmaxPolicy):
    def __init__(self, actions, states, all_actions=("walk", "tram"), discount=1.0, learning_rate=0.1,
                 value_learning_rate=0.1, seed=0):
        super().__init__(actions, states, all_actions, discount, learning_rate, value_learning_rate, seed)
        self.step_weight = 1.0

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        with torch.no_grad():
            target = reward + (0.0 if is_end else self.discount * float(self.state_value(next_state)))
            delta = target - float(self.state_value(state))
        weight = self.step_weight
        self.step_weight = 1.0 if is_end else weight * self.discount
        self.value_optimizer.zero_grad()
        ((self.state_value(state) - target) ** 2 / 2).backward()
        self.policy_optimizer.zero_grad()
        log_pi = torch.log(self.pi(state))[self.actions(state).index(action)]
        (-weight * delta * log_pi).backward()
        self.policy_optimizer.step()
        self.value_optimizer.step()
"""


# A correct agent written another way: rng.choices and numpy for the estimators, masked logits and inverse-CDF
# sampling for the policy, vectorised losses with separate backward passes.
VARIANT = Submission(
    "variant",
    edits=[
        replace_answer(EST, VARIANT_EST),
        replace_answer(CV, VARIANT_CV),
        replace_answer(PI, VARIANT_PI),
        replace_answer(RB, VARIANT_RB),
        replace_answer(AC, VARIANT_AC),
    ],
)

# true_mean as a student of torch or numpy writes it: a 0-d tensor (float32, torch's
# default) or a 0-d array, both real scalars holding the mean (issue #14).
TORCH_TRUE_MEAN = '''def true_mean(points, weights):
    """The exact mean sum_i p_i x_i, where p_i = weights[i] / sum(weights)."""
    w = torch.tensor(weights)
    return (w / w.sum() * torch.tensor(points)).sum()
'''
NUMPY_TRUE_MEAN = '''import numpy as np


def true_mean(points, weights):
    """The exact mean sum_i p_i x_i, where p_i = weights[i] / sum(weights)."""
    p = np.asarray(weights, dtype=float)
    return np.tensordot(p / p.sum(), np.asarray(points, dtype=float), axes=1)
'''


def with_true_mean(name: str, source: str) -> Submission:
    """The solution with its true_mean replaced by `source`."""

    def edit(notebook) -> None:
        cell = find_cell(notebook, EST)
        start = cell.source.index("def true_mean")
        end = cell.source.index("def sample_index")
        cell.source = cell.source[:start] + source + "\n\n" + cell.source[end:]

    return Submission(name, edits=[edit])


# Every correct agent written another way: each must get full marks under every seed.
VARIANTS = [
    VARIANT,
    with_true_mean("true_mean_in_torch", TORCH_TRUE_MEAN),
    with_true_mean("true_mean_in_numpy", NUMPY_TRUE_MEAN),
]


# --- Written after the hidden tests of issue #14, as other students would: they measure
# the method (how many the tests tell apart on the first try, before any mending).

# Plain Python with bisect on the running sums; the noise drawn before the index.
BISECT_EST = """import bisect
import itertools


def true_mean(points, weights):
    total = math.fsum(weights)
    return math.fsum(x * w / total for x, w in zip(points, weights))


def sample_index(weights, rng):
    cumulative = list(itertools.accumulate(weights))
    return min(bisect.bisect_right(cumulative, rng.random() * cumulative[-1]), len(weights) - 1)


def single_sample(points, weights, rng):
    return points[sample_index(weights, rng)]


def two_sample_mean(points, weights, rng):
    i, j = sample_index(weights, rng), sample_index(weights, rng)
    return 0.5 * points[i] + 0.5 * points[j]


def noisy_sample(points, weights, rng):
    noise = rng.gauss(0.0, 1.0)
    return noise + points[sample_index(weights, rng)]
"""
BISECT_CV = """def control_variate_sample(points, weights, offsets, rng):
    i = sample_index(weights, rng)
    return points[i] + true_mean(offsets, weights) - offsets[i]
"""
# The estimators in torch: values as 0-d float64 tensors, indices from rng.choices.
TORCH_EST = """def true_mean(points, weights):
    w = torch.tensor(weights, dtype=torch.float64)
    return torch.dot(w / w.sum(), torch.tensor(points, dtype=torch.float64))


def sample_index(weights, rng):
    return rng.choices(range(len(weights)), weights)[0]


def single_sample(points, weights, rng):
    return torch.tensor(points, dtype=torch.float64)[sample_index(weights, rng)]


def two_sample_mean(points, weights, rng):
    x = torch.tensor(points, dtype=torch.float64)
    return x[rng.choices(range(len(points)), weights, k=2)].mean()


def noisy_sample(points, weights, rng):
    return single_sample(points, weights, rng) + rng.gauss(0.0, 1.0)
"""
TORCH_CV = """def control_variate_sample(points, weights, offsets, rng):
    i = sample_index(weights, rng)
    return torch.tensor(points[i] - offsets[i], dtype=torch.float64) + true_mean(offsets, weights)
"""
# The policy read straight off theta's column, a log-softmax, and rng.choices to sample.
COLUMN_PI = """class SoftmaxPolicy(PolicyGradientAgent):
    def pi(self, state):
        column = self.policy.weight[:, self.states.index(state)]
        logits = torch.stack([column[self.all_actions.index(a)] for a in self.actions(state)])
        return torch.exp(torch.log_softmax(logits, dim=0))

    def get_action(self, state):
        with torch.no_grad():
            weights = self.pi(state).tolist()
        return self.rng.choices(self.actions(state), weights=weights)[0]

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        pass
"""
# REINFORCE: G_t as explicit discounted sums, a loss per step, two backward passes.
LOOPS_RB = """class ReinforceWithBaseline(SoftmaxPolicy):
    def __init__(self, actions, states, all_actions=("walk", "tram"), discount=1.0, learning_rate=0.1,
                 value_learning_rate=0.1, seed=0):
        super().__init__(actions, states, all_actions, discount, learning_rate, value_learning_rate, seed)
        self.rollout = []

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        self.rollout.append((state, action, reward))
        if is_end:
            self.update(self.rollout)
            self.rollout = []

    def update(self, steps):
        T = len(steps)
        G = [sum(self.discount ** (k - t) * steps[k][2] for k in range(t, T)) for t in range(T)]
        self.policy_optimizer.zero_grad()
        self.value_optimizer.zero_grad()
        policy_terms, value_terms = [], []
        for t, (s, a, _) in enumerate(steps):
            v = self.state_value(s)
            log_pi = torch.log_softmax(torch.log(self.pi(s)), dim=0)[self.actions(s).index(a)]
            policy_terms.append(-(self.discount ** t) * (G[t] - v.item()) * log_pi)
            value_terms.append(0.5 * (G[t] - v) ** 2)
        torch.stack(policy_terms).sum().backward()
        torch.stack(value_terms).sum().backward()
        self.policy_optimizer.step()
        self.value_optimizer.step()
"""
# Actor-critic with a step counter t (gamma ** t), the critic's target from .item().
COUNTER_AC = """class ActorCritic(SoftmaxPolicy):
    def __init__(self, actions, states, all_actions=("walk", "tram"), discount=1.0, learning_rate=0.1,
                 value_learning_rate=0.1, seed=0):
        super().__init__(actions, states, all_actions, discount, learning_rate, value_learning_rate, seed)
        self.t = 0
        self.step_weight = 1.0

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        v_next = 0.0 if is_end else self.state_value(next_state).item()
        v = self.state_value(state)
        delta = reward + self.discount * v_next - v.item()
        log_pi = torch.log(self.pi(state)[self.actions(state).index(action)])
        loss = -(self.discount ** self.t) * delta * log_pi + 0.5 * (reward + self.discount * v_next - v) ** 2
        self.policy_optimizer.zero_grad()
        self.value_optimizer.zero_grad()
        loss.backward()
        self.policy_optimizer.step()
        self.value_optimizer.step()
        self.t = 0 if is_end else self.t + 1
        self.step_weight = self.discount ** self.t
"""

NEW_VARIANTS = [
    Submission("bisect_estimators", edits=[replace_answer(EST, BISECT_EST), replace_answer(CV, BISECT_CV)]),
    Submission("torch_estimators", edits=[replace_answer(EST, TORCH_EST), replace_answer(CV, TORCH_CV)]),
    Submission("policy_from_theta_columns", edits=[replace_answer(PI, COLUMN_PI)]),
    Submission("reinforce_with_loops", edits=[replace_answer(RB, LOOPS_RB)]),
    Submission("actor_critic_with_a_counter", edits=[replace_answer(AC, COUNTER_AC)]),
    Submission(
        "all_of_them",
        edits=[
            replace_answer(EST, BISECT_EST),
            replace_answer(CV, TORCH_CV),
            replace_answer(PI, COLUMN_PI),
            replace_answer(RB, LOOPS_RB),
            replace_answer(AC, COUNTER_AC),
        ],
    ),
]
VARIANTS += NEW_VARIANTS

NEW_MUTANTS = [
    Mutant(
        "running sum added after the comparison",
        (
            Edit(
                EST,
                "        running += w\n        if u < running:\n            return i\n",
                "        if u < running:\n            return i\n        running += w\n",
            ),
        ),
        ("estimators", "control_variate"),
    ),
    Mutant(
        "the offset taken at a second sampled index",
        (
            Edit(
                CV,
                "return points[i] - (offsets[i] - true_mean(offsets, weights))",
                "return points[i] - (offsets[sample_index(weights, rng)] - true_mean(offsets, weights))",
            ),
        ),
        ("control_variate",),
    ),
    Mutant(
        "softmax over every action, then the valid rows",
        (Edit(PI, "return torch.softmax(logits[indices], dim=0)", "return torch.softmax(logits, dim=0)[indices]"),),
        ("softmax_policy",),
    ),
    Mutant(
        "get_action choosing uniformly with self.rng",
        (
            Edit(
                PI,
                "        index = int(torch.multinomial(probabilities, 1, generator=self.generator))\n"
                "        return self.actions(state)[index]\n",
                "        return self.rng.choice(self.actions(state))\n",
            ),
        ),
        ("softmax_policy",),
    ),
    Mutant(
        "rewards-to-go without the discount",
        (Edit(RB, "to_go = step_reward + self.discount * to_go", "to_go = step_reward + to_go"),),
        ("reinforce_baseline",),
    ),
    Mutant(
        "actor-critic TD error from the critic after its step",
        (
            Edit(
                AC,
                "        policy_loss = -self.step_weight * delta.detach() * log_probability\n"
                "        value_loss = 0.5 * delta ** 2\n"
                "        self.policy_optimizer.zero_grad()\n"
                "        self.value_optimizer.zero_grad()\n"
                "        (policy_loss + value_loss).backward()\n"
                "        self.policy_optimizer.step()\n"
                "        self.value_optimizer.step()\n",
                "        self.value_optimizer.zero_grad()\n"
                "        (0.5 * delta ** 2).backward()\n"
                "        self.value_optimizer.step()\n"
                "        delta = target - self.state_value(state)\n"
                "        self.policy_optimizer.zero_grad()\n"
                "        (-self.step_weight * delta.detach() * log_probability).backward()\n"
                "        self.policy_optimizer.step()\n",
            ),
        ),
        ("actor_critic",),
    ),
]
MUTANTS += NEW_MUTANTS

# A second set, written after the first was graded (also judged on its first try).
CATEGORICAL_PI = """class SoftmaxPolicy(PolicyGradientAgent):
    def pi(self, state):
        logits = self.policy(self.phi(state))
        rows = torch.tensor([self.all_actions.index(a) for a in self.actions(state)])
        return torch.distributions.Categorical(logits=logits.index_select(0, rows)).probs

    def get_action(self, state):
        with torch.no_grad():
            probabilities = self.pi(state)
        (index,) = torch.multinomial(probabilities, 1, generator=self.generator).tolist()
        return self.actions(state)[index]

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        pass
"""
# The critic stepped first, the actor's delta taken from the values before it.
CRITIC_FIRST_AC = """class ActorCritic(SoftmaxPolicy):
    def __init__(self, actions, states, all_actions=("walk", "tram"), discount=1.0, learning_rate=0.1,
                 value_learning_rate=0.1, seed=0):
        super().__init__(actions, states, all_actions, discount, learning_rate, value_learning_rate, seed)
        self.step_weight = 1.0

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        with torch.no_grad():
            target = reward if is_end else reward + self.discount * self.state_value(next_state).item()
            delta = target - self.state_value(state).item()
        self.value_optimizer.zero_grad()
        (0.5 * (target - self.state_value(state)) ** 2).backward()
        self.value_optimizer.step()
        self.policy_optimizer.zero_grad()
        log_pi = torch.log(self.pi(state))[self.actions(state).index(action)]
        (-self.step_weight * delta * log_pi).backward()
        self.policy_optimizer.step()
        self.step_weight = 1.0 if is_end else self.step_weight * self.discount
"""
SECOND_VARIANTS = [
    Submission("categorical_policy", edits=[replace_answer(PI, CATEGORICAL_PI)]),
    Submission("critic_stepped_first", edits=[replace_answer(AC, CRITIC_FIRST_AC)]),
]
VARIANTS += SECOND_VARIANTS

SECOND_MUTANTS = [
    Mutant(
        "the offsets mean estimated from 100 samples",
        (
            Edit(
                CV,
                "return points[i] - (offsets[i] - true_mean(offsets, weights))",
                "estimate = sum(offsets[sample_index(weights, rng)] for _ in range(100)) / 100\n"
                "    return points[i] - (offsets[i] - estimate)",
            ),
        ),
        ("control_variate",),
    ),
    Mutant(
        "pi in alphabetical order of the actions",
        (
            Edit(
                PI,
                "indices = [self.all_actions.index(a) for a in self.actions(state)]",
                "indices = [self.all_actions.index(a) for a in sorted(self.actions(state))]",
            ),
        ),
        ("softmax_policy",),
    ),
    Mutant(
        "critic loss averaged over the rollout",
        (
            Edit(
                RB,
                "        (policy_loss + value_loss).backward()\n        self.policy_optimizer.step()\n"
                "        self.value_optimizer.step()\n        self.rollout = []\n",
                "        (policy_loss + value_loss / len(self.rollout)).backward()\n        "
                "self.policy_optimizer.step()\n"
                "        self.value_optimizer.step()\n        self.rollout = []\n",
            ),
        ),
        ("reinforce_baseline",),
    ),
    Mutant(
        "advantages normalised over the rollout",
        (
            Edit(
                RB,
                "        policy_loss, value_loss = 0.0, 0.0\n",
                "        values = torch.stack([self.state_value(s).detach() for s, _, _ in self.rollout])\n"
                "        raw = torch.tensor(returns) - values\n"
                "        scale = raw.std() if len(raw) > 1 else torch.tensor(1.0)\n"
                "        policy_loss, value_loss = 0.0, 0.0\n",
            ),
            Edit(RB, "advantage = to_go - value.detach()", "advantage = (raw[t] - raw.mean()) / (scale + 1e-8)"),
        ),
        ("reinforce_baseline",),
    ),
    Mutant(
        "step weight reset before the last step of a rollout",
        (
            Edit(
                AC,
                "        value = self.state_value(state)\n        if is_end:\n",
                "        if is_end:\n            self.step_weight = 1.0\n        value = self.state_value(state)\n   "
                "     if is_end:\n",
            ),
        ),
        ("actor_critic",),
    ),
]
MUTANTS += SECOND_MUTANTS


def mutant_submission(mutant: Mutant) -> Submission:
    return Submission(
        mutant.name.replace(" ", "_").replace(",", "").replace("(", "").replace(")", "").replace("^", ""),
        edits=list(mutant.edits),
    )
