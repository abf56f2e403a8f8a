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
ONE_STEP = '''        log_probabilities = [
            torch.log(self.pi(step_state)[self.actions(step_state).index(step_action)])
            for step_state, step_action, _ in self.rollout
        ]
        loss = -utility * torch.stack(log_probabilities).sum()
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
'''

MUTANTS = [
    # The lecture's first version: imitation of its own rollouts, whatever they earned.
    Mutant("no utility weighting", (Edit(ANSWER, LOSS, "loss = -torch.stack(log_probabilities).sum()"),),
           ("feedback",)),
    Mutant("wrong sign of the loss", (Edit(ANSWER, LOSS, "loss = utility * torch.stack(log_probabilities).sum()"),),
           ("feedback", "learning")),
    Mutant("softmax over every action, then the valid ones kept (unnormalised)", (
        Edit(ANSWER, SOFTMAX, "return torch.softmax(logits, dim=0)[rows]"),), ("policy",)),
    Mutant("softmax over every action (unmasked)", (Edit(ANSWER, SOFTMAX, "return torch.softmax(logits, dim=0)"),),
           ("policy",)),
    Mutant("exponentials not normalised", (Edit(ANSWER, SOFTMAX, "return torch.exp(logits[rows])"),), ("policy",)),
    Mutant("argmax instead of sampling", (
        Edit(ANSWER, SAMPLE, "return self.actions(state)[int(torch.argmax(torch.tensor(probabilities)))]"),),
        ("sampling",)),
    # The lecture's later version: it samples among every action, invalid ones included.
    Mutant("sampling among every action, invalid ones included", (
        Edit(ANSWER, SAMPLE, "all_probabilities = torch.softmax(self.model(self.phi(state)), dim=0)\n"
                             "        return self.all_actions[int(torch.multinomial(all_probabilities, 1, "
                             "generator=self.generator))]"),), ("sampling",)),
    Mutant("rollout not reset", (Edit(ANSWER, "        self.rollout = []\n        ### END SOLUTION",
                                      "        ### END SOLUTION"),), ("feedback",)),
    Mutant("an optimizer step per transition", (Edit(ANSWER, ONE_STEP, '''        for step_state, step_action, _ in self.rollout:
            probabilities = self.pi(step_state)
            loss = -utility * torch.log(probabilities[self.actions(step_state).index(step_action)])
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
'''),), ("feedback",)),
    Mutant("updating at every step of the rollout", (Edit(ANSWER, "        if not is_end:\n            return\n", ""),
                                                       Edit(ANSWER, "        self.rollout = []\n        ### END",
                                                            "        if is_end:\n            self.rollout = []\n"
                                                            "        ### END")), ("feedback",)),
    Mutant("discount ignored", (Edit(ANSWER, "sum(self.discount ** t * step_reward", "sum(step_reward"),),
           ("feedback",)),
    # The lecture's loss: cross-entropy over every action, so invalid logits get gradients.
    # Issue 14. Randomness from a generator other agents share: two agents built with the
    # same seed choose differently.
    Mutant("sampling with torch's global generator", (
        Edit(ANSWER, SAMPLE, "return self.actions(state)[int(torch.multinomial(torch.tensor(probabilities), 1))]"),),
        ("sampling",)),
    Mutant("sampling with Python's random module", (
        Edit(ANSWER, SAMPLE, "return random.choices(self.actions(state), weights=probabilities)[0]"),),
        ("sampling",)),
    # Always the likelier action, with a pi that agrees (one-hot on it): checked against its
    # own pi alone, get_action looked right.
    Mutant("argmax, with a one-hot pi to match", (
        Edit(ANSWER, SOFTMAX, "probabilities = torch.softmax(logits[rows], dim=0)\n"
                              "        return (probabilities == probabilities.max()).float()"),
        Edit(ANSWER, SAMPLE, "return self.actions(state)[probabilities.index(max(probabilities))]")),
        ("sampling",)),
    # "An agent never sees the MDP": these read the notebook's own tram instead of self.actions.
    Mutant("get_action reads the notebook's mdp", (
        Edit(ANSWER, SAMPLE, "return self.rng.choices(mdp.actions(state), weights=probabilities)[0]"),),
        ("sampling",)),
    Mutant("incorporate_feedback reads the notebook's mdp", (
        Edit(ANSWER, "[self.actions(step_state).index(step_action)]", "[mdp.actions(step_state).index(step_action)]"),),
        ("feedback",)),
    # A controller that plays the course tram's pi* (from value iteration), learning nothing;
    # its pi says so (one-hot on pi*'s action).
    Mutant("a fixed controller that plays pi* of the course tram", (
        Edit(ANSWER, SOFTMAX, "best = optimal.policy[state]\n"
                              "        return torch.tensor([1.0 if a == best else 0.0 for a in self.actions(state)])"),
        Edit(ANSWER, SAMPLE, "return self.actions(state)[probabilities.index(max(probabilities))]"),
        Edit(ANSWER, "self.rollout.append((state, action, reward))", "return")),
        ("sampling", "learning")),
    Mutant("cross-entropy over every action in the loss", (Edit(ANSWER, ONE_STEP, '''        targets = torch.tensor([self.all_actions.index(a) for _, a, _ in self.rollout])
        logits = torch.stack([self.model(self.phi(s)) for s, _, _ in self.rollout])
        loss = utility * torch.nn.functional.cross_entropy(logits, targets, reduction="sum")
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
'''),), ("feedback",)),
]

# A correct agent written differently: masked logits and log_softmax, torch.multinomial
# with the agent's generator, the utility accumulated backwards, the buffer kept as two
# lists and cleared in place, the loss as one vectorised expression.
VARIANT_REINFORCE = '''class Reinforce(LinearSoftmaxAgent):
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
'''



# A correct agent written another way: Masked logits and log_softmax, torch.multinomial, the utility accumulated backwards, other buffers.
VARIANT = Submission("variant", edits=[replace_answer(ANSWER, VARIANT_REINFORCE)])

# Every correct agent written another way: each must get full marks under every seed.
VARIANTS = [VARIANT]


def mutant_submission(mutant: Mutant) -> Submission:
    name = "".join(c if c.isalnum() else "_" for c in mutant.name)
    return Submission(name, edits=list(mutant.edits))
