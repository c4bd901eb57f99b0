"""Direct Preference Optimisation (DPO) loss over sequence log-likelihoods.

Notation: B pairs. For each pair the policy and a frozen reference model give the log-likelihood
(sum of token log-probabilities) of the chosen output ``y_w`` (annotated safe) and of the rejected
output ``y_l`` (risky counterfactual). With

    delta = (log pi(y_w) - log pi_ref(y_w)) - (log pi(y_l) - log pi_ref(y_l))

the loss is ``-log sigmoid(beta * delta)`` averaged over the batch (Rafailov et al. 2023, the
``sigmoid`` loss of trl's DPOTrainer; beta defaults to 0.1 there and here).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class DPOOutput:
    """Loss and the detached diagnostics trl logs.

    ``chosen_reward`` / ``rejected_reward``: ``beta * (log pi - log pi_ref)`` [B];
    ``accuracy``: fraction of pairs whose chosen reward exceeds the rejected one.
    """

    loss: torch.Tensor
    chosen_reward: torch.Tensor
    rejected_reward: torch.Tensor
    accuracy: float


def dpo_loss(policy_chosen: torch.Tensor, policy_rejected: torch.Tensor,
             ref_chosen: torch.Tensor, ref_rejected: torch.Tensor, beta: float = 0.1) -> DPOOutput:
    """DPO sigmoid loss from log-likelihoods, each [B] (sums of token log-probs, natural log)."""
    if beta <= 0:
        raise ValueError(f"beta must be > 0, got {beta}")
    chosen_ratio = policy_chosen - ref_chosen
    rejected_ratio = policy_rejected - ref_rejected
    loss = -F.logsigmoid(beta * (chosen_ratio - rejected_ratio)).mean()
    chosen_reward = (beta * chosen_ratio).detach()
    rejected_reward = (beta * rejected_ratio).detach()
    accuracy = float((chosen_reward > rejected_reward).float().mean())
    return DPOOutput(loss, chosen_reward, rejected_reward, accuracy)
