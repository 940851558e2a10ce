"""
Hyper-parameters of the DDPG agents (paper section 3.2, eq. 23-27), without torch.

:class:`DDPGConfig` and the network sizes live here, not in :mod:`.agent` (which imports
torch, about 4 s of CPU), so that the trainer node and the tools can read and check their
parameters before torch is imported; :mod:`.agent` re-exports them.
"""

from typing import NamedTuple

ACTOR_HIDDEN = (32, 64)
"""Hidden layer sizes of the actor (section 3.2)."""
CRITIC_HIDDEN = (32, 32)
"""Hidden layer sizes of the critic (section 3.2)."""


class DDPGConfig(NamedTuple):
    """Hyper-parameters of one joint's agent (documented in ``doc/ddpg.md``)."""

    gamma: float = 0.9
    """Discount factor of the Bellman target (eq. 23)."""
    tau: float = 0.005
    """Soft update rate of eq. 26."""
    actor_lr: float = 1e-4
    """Adam learning rate of the actor (eq. 25)."""
    critic_lr: float = 1e-3
    """Adam learning rate of the critic (eq. 24)."""
    bc_lr: float = 3e-3
    """Adam learning rate of the supervised warm start (documented deviation)."""
    bc_weight: float = 0.0
    """Weight of an optional behaviour-cloning term added to the actor loss (0: pure DDPG)."""
    grad_clip: float = 0.0
    """Max global gradient norm of the actor and critic steps (0: no clipping)."""
    policy_delay: int = 1
    """Actor (and target) update every this many critic updates (TD3-style; 1: DDPG)."""
    target_noise: float = 0.0
    """Std of the clipped noise on mu'(Gamma') in the Bellman target (TD3-style; 0: DDPG)."""
    target_noise_clip: float = 0.5
    """Bound of that noise (normalised action units)."""
    q_normalise: bool = False
    """Divide the actor's Q term by the batch's mean |Q| (TD3+BC scaling; False: eq. 25)."""
    logit_bound: float = 0.0
    """Penalise actor pre-activations beyond +-this in the BC losses (0: off), see bc_update."""
    twin_critics: bool = False
    """TD3's clipped double Q: two critics, the Bellman target takes the smaller (False: one)."""
    actor_hidden: tuple = ACTOR_HIDDEN
    """Hidden layer sizes of the actor (the paper's 32, 64 by default)."""
    critic_hidden: tuple = CRITIC_HIDDEN
    """Hidden layer sizes of the critic(s) (the paper's 32, 32 by default)."""
    rl_logit_weight: float = 0.0
    """Weight of the logit penalty in the actor loss when there is no BC term (0: none)."""
    final_init: float = 0.0
    """Draw the last layers of actor and critic(s) from U[-this, this] (Lillicrap et al. 2016,
    section 7: 3e-3; 0: PyTorch's default init, the shipped runs), see init_final_layer."""
    central_critic: bool = False
    """Centralised critic (MADDPG, Lowe et al. 2017; training only): the critic(s) see both
    joints' features, Q_j([Gamma_j, Gamma_k], a_j), the actor still mu_j(Gamma_j); the
    agent's observations are then [Gamma_j, Gamma_k] (2 obs_dim wide), see DDPGAgent."""
