"""Submissions of ps4_control_variates that the grader must judge right: classic bugs
(mutants) and a correct solution written another way."""

from __future__ import annotations

from notebook_edits import Edit, Mutant, Submission, replace_answer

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
    Mutant("unnormalised probabilities", (
        Edit(EST, "u = rng.random() * sum(weights)", "u = rng.random()"),), ("estimators", "control_variate")),
    Mutant("true mean without normalising the weights", (
        Edit(EST, "return sum(w * x for w, x in zip(weights, points)) / total",
             "return sum(w * x for w, x in zip(weights, points))"),), ("estimators",)),
    Mutant("the pair sampled without replacement", (
        Edit(EST, "    first = points[sample_index(weights, rng)]\n    second = points[sample_index(weights, rng)]\n",
             "    i = j = sample_index(weights, rng)\n    while j == i:\n        j = sample_index(weights, rng)\n"
             "    first, second = points[i], points[j]\n"),), ("estimators",)),
    Mutant("noise with standard deviation 2", (
        Edit(EST, "rng.gauss(0.0, 1.0)", "rng.gauss(0.0, 2.0)"),), ("estimators",)),
    Mutant("control variate without its mean", (
        Edit(CV, "return points[i] - (offsets[i] - true_mean(offsets, weights))", "return points[i] - offsets[i]"),),
        ("control_variate",)),
    Mutant("control variate added instead of subtracted", (
        Edit(CV, "return points[i] - (offsets[i] - true_mean(offsets, weights))",
             "return points[i] + (offsets[i] - true_mean(offsets, weights))"),), ("control_variate",)),
    # --- the policy
    Mutant("argmax instead of sampling", (
        Edit(PI, "index = int(torch.multinomial(probabilities, 1, generator=self.generator))",
             "index = int(torch.argmax(probabilities))"),), ("softmax_policy",)),
    Mutant("softmax over every action, valid or not", (
        Edit(PI, "return torch.softmax(logits[indices], dim=0)", "return torch.softmax(logits, dim=0)"),),
        ("softmax_policy",)),
    # --- REINFORCE with a baseline
    Mutant("no utility weighting", (
        Edit(RB, "policy_loss = policy_loss - self.discount ** t * advantage * log_probability",
             "policy_loss = policy_loss - log_probability"),), ("reinforce_baseline",)),
    Mutant("REINFORCE loss with the wrong sign", (
        Edit(RB, "policy_loss = policy_loss - self.discount ** t * advantage * log_probability",
             "policy_loss = policy_loss + self.discount ** t * advantage * log_probability"),),
        ("reinforce_baseline", "learning")),
    Mutant("full return instead of rewards-to-go", (
        Edit(RB, "advantage = to_go - value.detach()", "advantage = returns[0] - value.detach()"),),
        ("reinforce_baseline",)),
    Mutant("action-dependent baseline V(next state)", (
        Edit(RB, "self.rollout.append((state, action, reward))", "self.rollout.append((state, action, reward, next_state))"),
        Edit(RB, "for _, _, step_reward in reversed(self.rollout):", "for _, _, step_reward, _ in reversed(self.rollout):"),
        Edit(RB, "for t, ((step_state, step_action, _), to_go)", "for t, ((step_state, step_action, _, step_next), to_go)"),
        Edit(RB, "advantage = to_go - value.detach()", "advantage = to_go - self.state_value(step_next).detach()"),
    ), ("reinforce_baseline",)),
    Mutant("baseline not detached in the policy loss", (
        Edit(RB, "advantage = to_go - value.detach()", "advantage = to_go - value"),), ("reinforce_baseline",)),
    Mutant("REINFORCE rollout not reset", (
        Edit(RB, "        self.rollout = []\n        ### END SOLUTION", "        ### END SOLUTION"),), ("reinforce_baseline",)),
    Mutant("REINFORCE without the factor gamma^t", (
        Edit(RB, "policy_loss = policy_loss - self.discount ** t * advantage * log_probability",
             "policy_loss = policy_loss - advantage * log_probability"),), ("reinforce_baseline",)),
    # --- the actor-critic
    Mutant("critic target not detached", (
        Edit(AC, "target = reward + self.discount * self.state_value(next_state).detach()",
             "target = reward + self.discount * self.state_value(next_state)"),), ("actor_critic",)),
    Mutant("TD error not detached in the policy loss", (
        Edit(AC, "policy_loss = -self.step_weight * delta.detach() * log_probability",
             "policy_loss = -self.step_weight * delta * log_probability"),), ("actor_critic",)),
    Mutant("critic bootstrapping from the end state", (
        Edit(AC, "        if is_end:\n            target = torch.tensor(reward)\n        else:\n", "        if True:\n"),),
        ("actor_critic",)),
    Mutant("actor-critic step weight not reset between rollouts", (
        Edit(AC, "self.step_weight = 1.0 if is_end else self.step_weight * self.discount",
             "self.step_weight = self.step_weight * self.discount"),), ("actor_critic",)),
    Mutant("actor-critic loss with the wrong sign", (
        Edit(AC, "policy_loss = -self.step_weight * delta.detach() * log_probability",
             "policy_loss = self.step_weight * delta.detach() * log_probability"),), ("actor_critic", "learning")),
]

# A correct solution written differently: other random calls (choices, normalvariate,
# inverse-CDF sampling with self.rng), numpy, masked logits, vectorised losses, one
# backward pass per loss, torch.no_grad targets. It must get full marks.
VARIANT_EST = '''import numpy as np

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
'''
VARIANT_CV = '''def control_variate_sample(points, weights, offsets, rng):
    total = sum(weights)
    offset_mean = 0.0
    for w, c in zip(weights, offsets):
        offset_mean += c * (w / total)
    i = sample_index(weights, rng)
    return points[i] - offsets[i] + offset_mean
'''
VARIANT_PI = '''class SoftmaxPolicy(PolicyGradientAgent):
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
'''
VARIANT_RB = '''class ReinforceWithBaseline(SoftmaxPolicy):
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
'''
VARIANT_AC = '''class ActorCritic(SoftmaxPolicy):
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
'''



# A correct agent written another way: rng.choices and numpy for the estimators, masked logits and inverse-CDF sampling for the policy,
# vectorised losses with separate backward passes.
VARIANT = Submission("variant", edits=[
    replace_answer(EST, VARIANT_EST), replace_answer(CV, VARIANT_CV), replace_answer(PI, VARIANT_PI),
    replace_answer(RB, VARIANT_RB), replace_answer(AC, VARIANT_AC),
])

# Every correct agent written another way: each must get full marks under every seed.
VARIANTS = [VARIANT]


def mutant_submission(mutant: Mutant) -> Submission:
    return Submission(mutant.name.replace(" ", "_").replace(",", "").replace("(", "").replace(")", "").replace("^", ""),
                      edits=list(mutant.edits))
