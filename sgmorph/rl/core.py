"""What the specialist (MLP SAC) and the generalist (Graph-SAC) have in common: an actor, a
twin critic and its frozen target copy on one device, one Adam over actor and critic, and
their checkpoint tensors."""

from __future__ import annotations

from typing import Callable

import torch
from torch import Tensor, nn

from sgmorph.config import SoftActorCritic
from sgmorph.rl.updates import load_module_tensors, make_adam, module_tensors


class ActorCritic:
    """An actor and a twin critic built by `make_critic` (twice: the critic and its target,
    which starts as a copy and is only ever soft-updated), trained by one Adam with the
    config's actor_lr and critic_lr, on `device`."""

    def __init__(self, actor: nn.Module, make_critic: Callable[[], nn.Module], config: SoftActorCritic,
                 device: torch.device) -> None:
        self.device = device
        self.actor = actor
        self.critic = make_critic()
        self.critic_target = make_critic()
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        for net in (self.actor, self.critic, self.critic_target):
            net.to(device)
        self.optimizer = make_adam([(self.actor.parameters(), config.actor_lr),
                                    (self.critic.parameters(), config.critic_lr)])

    def tensors(self) -> dict[str, Tensor]:
        """All weights, the target's and the optimiser state, for a checkpoint."""
        return module_tensors(self._modules(), self.optimizer)

    def load_tensors(self, tensors: dict[str, Tensor]) -> None:
        """Inverse of tensors()."""
        load_module_tensors(self._modules(), self.optimizer, tensors)

    def _modules(self) -> dict[str, nn.Module]:
        return {"actor": self.actor, "critic": self.critic, "critic_target": self.critic_target}
