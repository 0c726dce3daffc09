"""Residual learning on the paper's controller: its command plus a bounded learned correction.

A residual policy acts with

    a = u_paper + c_max tanh(W h + b),

where ``u_paper`` is the paper's controller's command for the agent (a field of the agent's
observation, so the policy stays a function of what the agent sees), ``h`` the actor's last
hidden layer and ``c_max`` the correction's bound (``max_correction``, in units of the
action box: 0.5 lets the policy change a command by at most half of top speed along each
axis). ``W`` and ``b`` start at zero, so at initialisation the policy's deterministic action
*is* the paper's command, bit for bit, and PPO's exploration noise is spread around it:
training starts from the paper's controller's safety and speed, not from a random policy.

:class:`ResidualActorCriticPolicy` is stable-baselines3's ``ActorCriticPolicy`` with that
mean (a diagonal Gaussian around it, as PPO's): ``PPO(ResidualActorCriticPolicy, env,
policy_kwargs={"command_index": i, "max_correction": 0.5})`` with ``i`` the observation
index of the command's x component (its y component follows).
"""

from __future__ import annotations

from typing import Any

import torch as th
from stable_baselines3.common.distributions import DiagGaussianDistribution, Distribution
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

from planners.validation import check_float, check_int

__all__ = ["DEFAULT_MAX_CORRECTION", "ResidualActorCriticPolicy"]

#: The default bound of the learned correction, in units of the action box.
DEFAULT_MAX_CORRECTION = 0.5


class ResidualActorCriticPolicy(ActorCriticPolicy):
    """PPO's actor-critic whose action mean is the observed paper command plus a correction.

    Parameters
    ----------
    observation_space, action_space, lr_schedule
        As stable-baselines3's ``ActorCriticPolicy``; the action space is a ``Box`` of
        shape (2,).
    command_index : int, >= 0
        Observation index of the paper's command's x component (y is the next index).
    max_correction : float, > 0
        ``c_max``: the largest change the policy can make to each component of the command.
    **kwargs
        ``ActorCriticPolicy``'s other arguments (``net_arch``, ``activation_fn``, ...);
        ``use_sde`` is refused.
    """

    def __init__(
        self,
        observation_space: Any,
        action_space: Any,
        lr_schedule: Any,
        *,
        command_index: int,
        max_correction: float = DEFAULT_MAX_CORRECTION,
        **kwargs: Any,
    ) -> None:
        if kwargs.get("use_sde"):
            raise ValueError("a residual policy is a diagonal Gaussian: use_sde must be False")
        n_obs = int(observation_space.shape[0])
        index = check_int(command_index, "command_index", low=0, high=n_obs - 2)
        bound = check_float(max_correction, "max_correction", low=0.0, low_open=True)
        if tuple(action_space.shape) != (2,):
            raise ValueError(
                f"a residual policy acts in 2-D; got action shape {action_space.shape}"
            )
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)
        self.command_index = index
        self.max_correction = bound

    def _build(self, lr_schedule: Any) -> None:
        """SB3's networks, then the correction's output layer set to zero (a = u_paper)."""
        super()._build(lr_schedule)
        nn.init.zeros_(self.action_net.weight)
        nn.init.zeros_(self.action_net.bias)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(command_index=self.command_index, max_correction=self.max_correction)
        return data

    def command(self, obs: th.Tensor) -> th.Tensor:
        """The paper's command read from the observations, shape (batch, 2)."""
        i = self.command_index
        return obs[..., i : i + 2].to(th.float32)

    def _residual_distribution(self, latent_pi: th.Tensor, obs: th.Tensor) -> Distribution:
        """The Gaussian around ``u_paper + c_max tanh(action_net(latent_pi))``."""
        assert isinstance(self.action_dist, DiagGaussianDistribution)
        correction = self.max_correction * th.tanh(self.action_net(latent_pi))
        return self.action_dist.proba_distribution(self.command(obs) + correction, self.log_std)

    def _latents(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        features = self.extract_features(obs)
        if self.share_features_extractor:
            return self.mlp_extractor(features)
        pi_features, vf_features = features
        return (
            self.mlp_extractor.forward_actor(pi_features),
            self.mlp_extractor.forward_critic(vf_features),
        )

    def forward(
        self, obs: th.Tensor, deterministic: bool = False
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Actions, values and log-probabilities, as ``ActorCriticPolicy.forward``."""
        latent_pi, latent_vf = self._latents(obs)
        distribution = self._residual_distribution(latent_pi, obs)
        actions = distribution.get_actions(deterministic=deterministic)
        log_prob = distribution.log_prob(actions)
        values = self.value_net(latent_vf)
        return actions.reshape((-1, *self.action_space.shape)), values, log_prob

    def evaluate_actions(
        self, obs: th.Tensor, actions: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Values, log-likelihoods and entropy, as ``ActorCriticPolicy.evaluate_actions``."""
        latent_pi, latent_vf = self._latents(obs)
        distribution = self._residual_distribution(latent_pi, obs)
        return self.value_net(latent_vf), distribution.log_prob(actions), distribution.entropy()

    def get_distribution(self, obs: th.Tensor) -> Distribution:
        """The action distribution at ``obs`` (what ``predict`` samples or takes the mean of)."""
        features = super().extract_features(obs, self.pi_features_extractor)
        latent_pi = self.mlp_extractor.forward_actor(features)
        return self._residual_distribution(latent_pi, obs)
