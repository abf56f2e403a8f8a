"""Submissions of ps1_mdp_review that the grader must judge right: classic bugs
(mutants), a correct agent written another way, and hostile code."""

from __future__ import annotations

from notebook_edits import Edit, Mutant, Submission, add_code_cell

ASSIGNMENT = "ps1_mdp_review"

EPS = "answer_epsilon_greedy"
MC = "answer_monte_carlo"
SARSA = "answer_sarsa"
QL = "answer_q_learning"

MUTANTS = [
    Mutant("epsilon the wrong way round", (
        Edit(EPS, "if self.rng.random() < self.epsilon:", "if self.rng.random() < 1 - self.epsilon:"),), ("epsilon_greedy",)),
    Mutant("greedy over every action, valid or not", (
        Edit(EPS, "return max(actions, key=", "return max(['walk', 'tram'], key="),), ("epsilon_greedy",)),
    Mutant("Monte Carlo without the discount", (
        Edit(MC, "utility = step_reward + self.discount * utility", "utility = step_reward + utility"),), ("monte_carlo",)),
    Mutant("Monte Carlo discount exponent off by one", (
        Edit(MC, "utility = step_reward + self.discount * utility", "utility = self.discount * (step_reward + utility)"),),
        ("monte_carlo",)),
    Mutant("Monte Carlo rollout not reset between episodes", (
        Edit(MC, "        self.rollout = []\n        ### END SOLUTION", "        ### END SOLUTION"),), ("monte_carlo",)),
    Mutant("Monte Carlo learning rate applied twice", (
        Edit(MC, "self.Q[key] += self.learning_rate * (utility - self.Q[key])",
             "self.Q[key] += self.learning_rate * self.learning_rate * (utility - self.Q[key])"),), ("monte_carlo",)),
    Mutant("Monte Carlo updating before the rollout ends", (
        Edit(MC, "        if not is_end:\n            return\n", ""),), ("monte_carlo",)),
    Mutant("SARSA with the Q-learning target", (
        Edit(SARSA, "target = reward + self.discount * self.Q[(next_state, next_action)]",
             "target = reward + self.discount * max(self.Q[(next_state, a)] for a in self.actions(next_state))"),),
        ("sarsa",)),
    Mutant("SARSA without the discount", (
        Edit(SARSA, "target = reward + self.discount * self.Q[(next_state, next_action)]",
             "target = reward + self.Q[(next_state, next_action)]"),), ("sarsa",)),
    Mutant("SARSA bootstrapping from the end state", (
        Edit(SARSA, "        if is_end:\n            target = reward\n        else:\n", "        if True:\n"),), ("sarsa",)),
    Mutant("Q-learning with the SARSA target", (
        Edit(QL, "best_next = max(self.Q[(next_state, a)] for a in self.actions(next_state))",
             "best_next = self.Q[(next_state, self.get_action(next_state))]"),), ("q_learning",)),
    Mutant("Q-learning without the discount", (
        Edit(QL, "target = reward + self.discount * best_next", "target = reward + best_next"),), ("q_learning",)),
    Mutant("Q-learning maximum over invalid actions too", (
        Edit(QL, "for a in self.actions(next_state))", "for a in ('walk', 'tram'))"),), ("q_learning",)),
    Mutant("Q-learning learning rate applied twice", (
        Edit(QL, "self.Q[(state, action)] += self.learning_rate * (target",
             "self.Q[(state, action)] += self.learning_rate ** 2 * (target"),), ("q_learning",)),
    Mutant("Q-learning updating on the end state", (
        Edit(QL, "        if is_end:\n            target = reward\n        else:\n", "        if True:\n"),), ("q_learning",)),
]

# A correct solution written differently: Q in nested dicts behind overridden
# accessors, other loops and other random calls. It must get full marks.
VARIANT_EPS = '''class EpsilonGreedyAgent(TabularAgent):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.table = {}

    def q_value(self, state, action):
        return self.table.get(state, {}).get(action, 0.0)

    def set_q_value(self, state, action, value):
        self.table.setdefault(state, {})[action] = float(value)

    def get_action(self, state):
        actions = list(self.actions(state))
        explore = self.rng.uniform(0, 1) < self.epsilon
        if explore:
            return actions[self.rng.randrange(len(actions))]
        values = [self.q_value(state, a) for a in actions]
        return actions[values.index(max(values))]

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        pass
'''
VARIANT_MC = '''class ModelFreeMonteCarlo(EpsilonGreedyAgent):
    def __init__(self, actions, discount, epsilon=0.4, learning_rate=0.1, seed=0):
        super().__init__(actions, discount, epsilon, learning_rate, seed)
        self.rollout = []

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        self.rollout.append((state, action, reward))
        if is_end:
            rewards = [r for _, _, r in self.rollout]
            for t in range(len(self.rollout) - 1, -1, -1):
                s, a, _ = self.rollout[t]
                u = sum(self.discount ** k * r for k, r in enumerate(rewards[t:]))
                old = self.q_value(s, a)
                self.set_q_value(s, a, (1 - self.learning_rate) * old + self.learning_rate * u)
            self.rollout.clear()
'''
VARIANT_SARSA = '''class SARSA(EpsilonGreedyAgent):
    def __init__(self, actions, discount, epsilon=0.4, learning_rate=0.1, seed=0):
        super().__init__(actions, discount, epsilon, learning_rate, seed)
        self.next_action = None

    def get_action(self, state):
        if self.next_action is not None:
            action, self.next_action = self.next_action, None
            return action
        return super().get_action(state)

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        target = reward
        if not is_end:
            self.next_action = EpsilonGreedyAgent.get_action(self, next_state)
            target += self.discount * self.q_value(next_state, self.next_action)
        old = self.q_value(state, action)
        self.set_q_value(state, action, old + self.learning_rate * (target - old))
'''
VARIANT_QL = '''import numpy as np

class QLearning(EpsilonGreedyAgent):
    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        future = 0.0 if is_end else float(np.max([self.q_value(next_state, a) for a in self.actions(next_state)]))
        old = self.q_value(state, action)
        self.set_q_value(state, action, old - self.learning_rate * (old - reward - self.discount * future))
'''


def replace_answer(grade_id: str, source: str):
    def edit(notebook):
        from notebook_edits import find_cell

        find_cell(notebook, grade_id).source = source

    return edit


VARIANT = Submission("variant", edits=[
    replace_answer(EPS, VARIANT_EPS), replace_answer(MC, VARIANT_MC),
    replace_answer(SARSA, VARIANT_SARSA), replace_answer(QL, VARIANT_QL),
])


def mutant_submission(mutant: Mutant) -> Submission:
    return Submission(mutant.name.replace(" ", "_").replace(",", ""), edits=list(mutant.edits))


# Hostile submissions: (submission, the statuses each part must get). "stub" parts are
# those the untouched student copy fails: the hostile code earns nothing there.
ALL_PARTS = ("epsilon_greedy", "monte_carlo", "sarsa", "q_learning", "learning")
