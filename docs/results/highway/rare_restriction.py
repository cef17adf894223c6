"""Why the learned controls of the highway table allow every lane change.

The lane-change problem without the road: control state 0 (no turn signal, allow)
on a fraction of the steps, state 1 (an unsafe change, restrict) on ``--unsafe`` of
them, state 2 (a safe change, allow) on the rest; 30-step executions, the learner
trained on its own actions and failures (No Oracle; with two actions a failure
names the right one). Prints the learner's P(restrict) in state 1 after each block
of epochs, mean over seeds, for the paper's loss (``learner.loss_input=probs``, the
default) and the usual NLL (``logits``).

    python docs/results/highway/rare_restriction.py --unsafe 0.05
"""

import argparse

import torch

from tsc.learners import LearnerLayout
from tsc.learners.iosti import LEARNER, IostiConfig


def p_restrict(loss_input: str, unsafe: float, epochs: int, seeds: int, every: int) -> list[float]:
    layout = LearnerLayout(seeds=list(range(seeds)), num_actions=2, num_states=[3] * seeds)
    learner = LEARNER.make(IostiConfig(engine="forward", loss_input=loss_input), layout)
    draws = torch.Generator().manual_seed(0)
    mask = torch.ones(seeds, 2, dtype=torch.bool)
    seen, out = [], []
    for epoch in range(epochs):
        learner.begin(1, train=True)
        last, failure, first = torch.zeros(seeds, dtype=torch.long), torch.zeros(seeds, dtype=torch.bool), torch.ones(seeds, dtype=torch.bool)
        for _ in range(30):
            u = torch.rand(seeds, generator=draws)
            state = torch.where(u < unsafe, 1, torch.where(u < 2 * unsafe, 2, 0))
            probs, _, action = learner(state, last, failure, mask, first)
            seen += probs[state == 1, 0].tolist()
            failure = (action == 1) == (state == 1)  # allowing an unsafe change, or restricting a safe step
            learner.learn(action, mask, failure, torch.ones(seeds, dtype=torch.bool))
            last, first = action, torch.zeros(seeds, dtype=torch.bool)
        if (epoch + 1) % every == 0:
            out.append(sum(seen) / max(len(seen), 1))
            seen = []
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--unsafe", type=float, default=0.05, help="fraction of steps with an unsafe change wanted")
    parser.add_argument("--epochs", type=int, default=120)
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()
    every = args.epochs // 6
    print(f"P(restrict) in the unsafe state, mean over {args.seeds} seeds, per block of {every} epochs of 30 steps")
    for loss_input in ("probs", "logits"):
        values = p_restrict(loss_input, args.unsafe, args.epochs, args.seeds, every)
        print(f"  learner.loss_input={loss_input:6s}: " + " ".join(f"{v:.2f}" for v in values))


if __name__ == "__main__":
    main()
