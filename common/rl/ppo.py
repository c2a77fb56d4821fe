"""PPO with the clipped surrogate (Schulman et al. 2017), beside A2C, over the same [T, B] rollouts.

`update` computes GAE with the current model once (`a2c.evaluate`, `a2c.gae`, on rewards times
`reward_scale`), then makes `epochs` passes over shuffled minibatches, each one `ppo_loss` ->
backward, clip, step. The old policy of the ratios is the behaviour policy, the rollout's `logp`:
a pipelined round's rollouts, one version old, are corrected against the weights that acted, so
V-trace is not needed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from torch import nn
from torch.distributions import Categorical

from common.rl.a2c import evaluate, gae, put_back, raise_first_failed, shared_checks
from common.rl.algorithms import Algorithm
from common.rl.model import as_tensor
from common.rl.recurrence import lstm_sequences
from common.rl.rollout import Rollout
from common.rl.schedule import TrainingOptions

CHUNK_MEMORY = ("replay", "worker")


@dataclass(frozen=True, kw_only=True)
class PPOConfig(TrainingOptions):
    """Learner hyper-parameters of PPO; defaults are torch-ac's MiniGrid PPO (rl-starter-files)."""

    lr: float = 1e-3
    """Adam learning rate, > 0."""
    adam_eps: float = 1e-8
    """Adam epsilon, > 0."""
    gamma: float = 0.99
    """Discount factor, in [0, 1]."""
    gae_lambda: float = 0.95
    """GAE lambda, in [0, 1]."""
    entropy_coef: float = 0.01
    """Weight of the entropy bonus, >= 0."""
    value_coef: float = 0.5
    """Weight of the value loss, >= 0."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip of each minibatch step, > 0."""
    clip_eps: float = 0.2
    """Clip range of the probability ratio (and of the value with clip_value), > 0."""
    epochs: int = 4
    """Passes over each rollout, >= 1."""
    minibatch_size: int = 256
    """Frames per minibatch, a multiple of recurrence; a rollout of fewer frames is one minibatch."""
    frames_per_env: int = 128
    """Steps each worker env collects per rollout (T), >= 1."""
    recurrence: int = 1
    """Steps of back-propagation through time per chunk, dividing frames_per_env; only changes the
    gradient with [model] use_memory."""
    chunk_memory: Literal["replay", "worker"] = "replay"
    """With use_memory, the memory each chunk starts from. replay: the learner runs the rollout chunk
    after chunk with the current weights before the update, from the worker's memory at its first
    step; worker (BabyAI's): the memory the worker acted with at each chunk's start, which workers
    then send every `recurrence` steps (the chunks are independent: one LSTM call for them all)."""
    clip_value: bool = True
    """Clip the value loss as torch-ac does: V may move at most clip_eps from its value at the update's start."""
    normalize_advantages: bool = False
    """Scale each update's advantages to mean 0, standard deviation 1 (torch-ac does not)."""

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the first field outside its allowed range."""
        def integer(x, lo):
            return isinstance(x, int) and not isinstance(x, bool) and x >= lo

        raise_first_failed(self, [
            *shared_checks(self),
            ("adam_eps", self.adam_eps > 0, "> 0"),
            ("clip_eps", self.clip_eps > 0, "> 0"),
            ("epochs", integer(self.epochs, 1), "an integer >= 1"),
            ("minibatch_size", integer(self.minibatch_size, 1), "an integer >= 1"),
            ("frames_per_env", integer(self.frames_per_env, 1), "an integer >= 1"),
            ("recurrence", integer(self.recurrence, 1), "an integer >= 1"),
            # (the integer checks first: a recurrence of 0 must not divide by zero here)
            ("recurrence", not integer(self.recurrence, 1) or self.frames_per_env % self.recurrence == 0,
             f"a divisor of frames_per_env ({self.frames_per_env})"),
            ("minibatch_size", not integer(self.recurrence, 1) or self.minibatch_size % self.recurrence == 0,
             f"a multiple of recurrence ({self.recurrence})"),
            ("chunk_memory", self.chunk_memory in CHUNK_MEMORY, f"one of {', '.join(map(repr, CHUNK_MEMORY))}"),
        ])


def make_optimizer(params, cfg: PPOConfig) -> torch.optim.Optimizer:
    """Adam at cfg.lr (foreach, as `a2c.make_optimizer`)."""
    return torch.optim.Adam(params, lr=cfg.lr, eps=cfg.adam_eps, foreach=True)


def ppo_loss(dist: Categorical, values: torch.Tensor, actions: torch.Tensor, old_logp: torch.Tensor,
             old_values: torch.Tensor, advantages: torch.Tensor, returns: torch.Tensor, cfg: PPOConfig,
             ) -> tuple[torch.Tensor, dict[str, float]]:
    """total = policy + value_coef * value + entropy_coef * entropy, means over any batch shape.

    old_logp, old_values, advantages and returns are targets (no gradient flows into them). Stats:
      losses/policy    -mean(min(r A, clip(r, 1 - eps, 1 + eps) A)), r = pi(a|s) / pi_old(a|s)
      losses/value     mean((V - R)^2), with clip_value the larger of it and the clipped V's
      losses/entropy   -mean(H(pi(.|s))), so a positive entropy_coef is a bonus
      losses/total     the minimised loss
      charts/clip_frac the share of samples whose ratio is outside [1 - eps, 1 + eps]
      charts/approx_kl mean((r - 1) - log r), an estimate of KL(pi_old || pi) that is never negative
    """
    old_logp, old_values = old_logp.detach(), old_values.detach()
    advantages, returns = advantages.detach(), returns.detach()
    eps = cfg.clip_eps
    log_ratio = dist.log_prob(actions) - old_logp
    ratio = log_ratio.exp()
    # L^CLIP = E[min(r A, clip(r, 1 - eps, 1 + eps) A)] (Schulman et al. 2017, eq. 7), ascended by descending -L.
    policy_loss = -torch.min(ratio * advantages, ratio.clamp(1 - eps, 1 + eps) * advantages).mean()
    value_loss = (values - returns).pow(2)
    if cfg.clip_value:
        # torch-ac's: the pessimistic of the errors of V and of V kept within eps of old V.
        clipped = old_values + (values - old_values).clamp(-eps, eps)
        value_loss = torch.max(value_loss, (clipped - returns).pow(2))
    value_loss = value_loss.mean()
    entropy_loss = -dist.entropy().mean()
    loss = policy_loss + cfg.value_coef * value_loss + cfg.entropy_coef * entropy_loss
    with torch.no_grad():
        clip_frac = ((ratio - 1).abs() > eps).float().mean()
        approx_kl = ((ratio - 1) - log_ratio).mean()  # Schulman's k3 estimator
    stats = {"losses/policy": policy_loss.item(), "losses/value": value_loss.item(),
             "losses/entropy": entropy_loss.item(), "losses/total": loss.item(),
             "charts/clip_frac": clip_frac.item(), "charts/approx_kl": approx_kl.item()}
    return loss, stats


def minibatches(n: int, size: int, generator: torch.Generator | None = None) -> list[torch.Tensor]:
    """A random permutation of range(n) cut into minibatches of `size` (the last may be smaller)."""
    return list(torch.randperm(n, generator=generator).split(size))


def update(model: nn.Module, optimizer: torch.optim.Optimizer, rollout: Rollout, cfg: PPOConfig,
           ) -> dict[str, float]:
    """PPO's epochs on one rollout (a2c.concat_rollouts joins several) -> stats averaged over minibatches.

    A minibatch holds minibatch_size / recurrence chunks of `recurrence` consecutive steps of one env
    (single steps by default). With use_memory each chunk starts from the memory the worker acted
    with at its start (chunk_memory "worker") or that the model reaches over the rollout before the
    update ("replay"; both `a2c.evaluate`), and the gradient flows back through the chunk: the
    minibatch's steps go through the non-recurrent part in one call, the LSTM over all its chunks in
    another (`common.rl.recurrence`), with no loop over steps. Raises ValueError if
    recurrence does not divide the rollout's T, and RuntimeError if a gradient is not finite, with
    the weights and the optimizer as they were before the update.
    """
    T, B, R = rollout.num_steps, rollout.num_envs, cfg.recurrence
    if T % R:
        raise ValueError(f"PPO recurrence {R} does not divide the rollout's {T} steps")
    # Cloned tensor by tensor: a deepcopy of the optimizer's state_dict costs ten times more. The
    # buffers too: batch norm's running statistics move at every forward pass, this evaluation's too.
    saved_params = [p.detach().clone() for p in (*model.parameters(), *model.buffers())]
    saved_state = {p: {k: v.clone() if torch.is_tensor(v) else v for k, v in state.items()}
                   for p, state in optimizer.state.items()}
    with torch.no_grad():
        _, old_values, last_value, starts = evaluate(model, rollout, R, from_worker=cfg.chunk_memory == "worker")
    device = old_values.device
    images, directions, tokens, actions, rewards, dones, old_logp = (
        as_tensor(a, device) for a in (rollout.images, rollout.directions, rollout.tokens, rollout.actions,
                                       rollout.rewards, rollout.dones, rollout.logp))
    actions = actions.long()
    rewards = rewards * cfg.reward_scale  # the learner's targets only: episodes report the env's
    advantages, returns = gae(rewards, old_values, dones, last_value, cfg.gamma, cfg.gae_lambda)
    if cfg.normalize_advantages:
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)

    # Chunk c holds steps (c // B) * R ... + R - 1 of env c % B (the columns of recurrence.as_chunks).
    num_chunks, per_minibatch = (T // R) * B, cfg.minibatch_size // R
    totals: dict[str, float] = {}
    steps = 0
    try:
        for _ in range(cfg.epochs):
            for chunks in minibatches(num_chunks, per_minibatch):
                chunks = chunks.to(device)
                env = chunks % B
                t = (chunks // B) * R + torch.arange(R, device=device).unsqueeze(1)  # R x n: step i of chunk j at (t[i, j], env[j])
                # Every step of the minibatch through the non-recurrent part at once, then the LSTM
                # over the chunks from their start memories, back-propagating through each chunk.
                x = model.encode(images[t, env].flatten(0, 1), directions[t, env].flatten(0, 1),
                                 model.encode_text(tokens[t, env].flatten(0, 1))).view(R, len(chunks), -1)
                if starts is not None:
                    h, _ = lstm_sequences(model.memory_rnn, x, starts[chunks // B, env], dones[t, env], final=False)
                    x = model.after_memory(x, h)
                dist, values = model.heads(x)  # over R x n
                loss, stats = ppo_loss(dist, values, actions[t, env], old_logp[t, env], old_values[t, env],
                                       advantages[t, env], returns[t, env], cfg)
                optimizer.zero_grad()
                loss.backward()
                grad_norm = nn.utils.clip_grad_norm_(model.parameters(), cfg.max_grad_norm, error_if_nonfinite=True)
                optimizer.step()
                stats["charts/grad_norm"] = grad_norm.item()
                for key, value in stats.items():
                    totals[key] = totals.get(key, 0.0) + value
                steps += 1
    except RuntimeError:
        # Earlier minibatches have stepped: put everything back, so that a refused update changes nothing.
        put_back((*model.parameters(), *model.buffers()), saved_params)
        optimizer.state.clear()
        optimizer.state.update(saved_state)
        raise
    stats = {key: total / steps for key, total in totals.items()}
    stats["charts/entropy"] = -stats["losses/entropy"]
    stats["charts/value_mean"] = old_values.mean().item()
    return stats


def memory_stride(cfg: PPOConfig) -> int | None:
    """With chunk_memory "worker", workers send their memory at every chunk's start."""
    return cfg.recurrence if cfg.chunk_memory == "worker" else None


ALGORITHM = Algorithm(PPOConfig, make_optimizer, update, memory_stride=memory_stride)
