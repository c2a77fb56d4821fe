"""A2C (paper section 2.2; Mnih et al. 2016, Wu et al. 2017) with GAE and V-trace.

Plain functions over [T, B] tensors (T steps, B envs), in the order `update` calls them:
`gae` or `vtrace` -> `a2c_loss` -> backward, clip, step. `dones[t]` means the episode ended
after action t, so nothing is bootstrapped across it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.distributions import Categorical

from common.rl import schedule
from common.rl.algorithms import Algorithm
from common.rl.model import as_tensor
from common.rl.recurrence import as_chunks, from_chunks, lstm_sequences
from common.rl.rollout import Rollout
from common.rl.schedule import TrainingOptions


@dataclass(frozen=True, kw_only=True)
class A2CConfig(TrainingOptions):
    """Learner hyper-parameters; defaults are torch-ac's MiniGrid A2C (rl-starter-files)."""

    lr: float = 1e-3
    """Learning rate, > 0."""
    gamma: float = 0.99
    """Discount factor, in [0, 1]."""
    gae_lambda: float = 0.95
    """GAE lambda, in [0, 1]; 1 gives plain n-step returns. V-trace (pipelined and async) uses it
    too, in its trace coefficients."""
    entropy_coef: float = 0.01
    """Weight of the entropy bonus, >= 0."""
    value_coef: float = 0.5
    """Weight of the value loss, >= 0."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip, > 0."""
    optimizer: str = "rmsprop"
    """"rmsprop" (A2C's usual choice) or "adam"."""
    rmsprop_alpha: float = 0.99
    """RMSprop smoothing constant, in [0, 1)."""
    rmsprop_eps: float = 1e-8
    """RMSprop epsilon, > 0."""
    adam_eps: float = 1e-8
    """Adam epsilon, > 0."""
    frames_per_env: int = 5
    """Steps each worker env collects per rollout (T), >= 1."""
    normalize_advantages: bool = False
    """Scale each update's advantages to mean 0, standard deviation 1."""
    vtrace_rho_bar: float = 1.0
    """V-trace clip on the importance weight in the TD error and policy gradient, > 0."""
    vtrace_c_bar: float = 1.0
    """V-trace clip on the trace-cutting importance weight, > 0."""

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the first field outside its allowed range."""
        raise_first_failed(self, [
            *shared_checks(self),
            ("optimizer", self.optimizer in ("rmsprop", "adam"), "one of 'rmsprop', 'adam'"),
            ("rmsprop_alpha", 0 <= self.rmsprop_alpha < 1, "in [0, 1)"),
            ("rmsprop_eps", self.rmsprop_eps > 0, "> 0"),
            ("adam_eps", self.adam_eps > 0, "> 0"),
            ("frames_per_env", isinstance(self.frames_per_env, int) and self.frames_per_env >= 1,
             "an integer >= 1"),
            ("vtrace_rho_bar", self.vtrace_rho_bar > 0, "> 0"),
            ("vtrace_c_bar", self.vtrace_c_bar > 0, "> 0"),
        ])


def shared_checks(cfg) -> list[tuple[str, bool, str]]:
    """(field, holds, allowed) for the settings A2C's and PPO's configs share."""
    return [
        ("lr", cfg.lr > 0, "> 0"),
        ("gamma", 0 <= cfg.gamma <= 1, "in [0, 1]"),
        ("gae_lambda", 0 <= cfg.gae_lambda <= 1, "in [0, 1]"),
        ("entropy_coef", cfg.entropy_coef >= 0, ">= 0"),
        ("value_coef", cfg.value_coef >= 0, ">= 0"),
        ("max_grad_norm", cfg.max_grad_norm > 0, "> 0"),
        *schedule.checks(cfg),
    ]


def raise_first_failed(cfg, checks: list[tuple[str, bool, str]]) -> None:
    """ValueError naming the first field of `checks` that does not hold."""
    for name, ok, allowed in checks:
        if not ok:  # NaN fails every comparison, so it is rejected too
            raise ValueError(f"{type(cfg).__name__}.{name} must be {allowed}, got {getattr(cfg, name)!r}")


def put_back(tensors, saved: list[torch.Tensor]) -> None:
    """Copy `saved` (clones taken before an update) back into `tensors`: a refused update changes nothing."""
    with torch.no_grad():
        for t, before in zip(tensors, saved):
            t.copy_(before)


def gae(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor,
        last_value: torch.Tensor, gamma: float, lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation (Schulman et al. 2016, eq. 16) -> (advantages, returns).

    rewards, values, dones: [T, B]; last_value: [B], V of the observation after step T-1.
    """
    not_done = (~dones).to(values.dtype)
    next_values = torch.cat([values[1:], last_value.unsqueeze(0)])  # T x B: V(s_{t+1})
    # A(s_t, a_t) = r_{t+1} + gamma V(s_{t+1}) - V(s_t), the paper's one-step advantage.
    deltas = rewards + gamma * not_done * next_values - values
    advantages = torch.zeros_like(values)
    running = torch.zeros_like(last_value)
    for t in reversed(range(values.shape[0])):
        running = deltas[t] + gamma * lam * not_done[t] * running
        advantages[t] = running
    return advantages, advantages + values


def vtrace(behaviour_logp: torch.Tensor, target_logp: torch.Tensor, rewards: torch.Tensor,
           values: torch.Tensor, dones: torch.Tensor, last_value: torch.Tensor, gamma: float,
           rho_bar: float, c_bar: float, lam: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """V-trace targets and policy-gradient advantages (Espeholt et al. 2018, IMPALA, eq. 1).

    All [T, B] but last_value [B]. lam discounts the traces as in IMPALA's remark 2, c_t = lam
    min(c_bar, pi/mu): with target == behaviour and rho_bar = c_bar = 1, vs are exactly the
    returns of `gae(..., lam)` (the n-step returns at lam = 1, where pg_advantages = vs - V too).
    """
    ratios = torch.exp(target_logp - behaviour_logp)  # pi(a_t|x_t) / mu(a_t|x_t)
    rhos = ratios.clamp(max=rho_bar)
    cs = lam * ratios.clamp(max=c_bar)
    discounts = gamma * (~dones).to(values.dtype)
    next_values = torch.cat([values[1:], last_value.unsqueeze(0)])  # T x B: V(x_{t+1})
    # delta_t V = rho_t (r_t + gamma V(x_{t+1}) - V(x_t))
    deltas = rhos * (rewards + discounts * next_values - values)
    # v_s - V(x_s) = delta_s V + gamma c_s (v_{s+1} - V(x_{s+1})), the recursive form of eq. 1.
    vs_minus_v = torch.zeros_like(values)
    running = torch.zeros_like(last_value)
    for t in reversed(range(values.shape[0])):
        running = deltas[t] + discounts[t] * cs[t] * running
        vs_minus_v[t] = running
    vs = vs_minus_v + values
    next_vs = torch.cat([vs[1:], last_value.unsqueeze(0)])  # v_{s+1}, bootstrapped by V at T
    # Policy gradient advantage: rho_s (r_s + gamma v_{s+1} - V(x_s)) (IMPALA section 4.2).
    pg_advantages = rhos * (rewards + discounts * next_vs - values)
    return vs, pg_advantages


_vtrace = vtrace  # `update` takes a keyword argument named `vtrace`, which hides this function


def make_optimizer(params, cfg: A2CConfig) -> torch.optim.Optimizer:
    """RMSprop (alpha, eps) or Adam (eps) at cfg.lr."""
    # foreach: one multi-tensor kernel per step instead of one per parameter (torch only picks
    # it by itself on GPUs); the update is the same, an RMSprop step 1.8 -> 1.1 ms.
    if cfg.optimizer == "rmsprop":
        return torch.optim.RMSprop(params, lr=cfg.lr, alpha=cfg.rmsprop_alpha, eps=cfg.rmsprop_eps, foreach=True)
    return torch.optim.Adam(params, lr=cfg.lr, eps=cfg.adam_eps, foreach=True)


def a2c_loss(dist: Categorical, values: torch.Tensor, actions: torch.Tensor,
             advantages: torch.Tensor, returns: torch.Tensor, cfg: A2CConfig,
             ) -> tuple[torch.Tensor, dict[str, float]]:
    """total = policy + value_coef * value + entropy_coef * entropy, means over any batch shape.

    advantages and returns are targets (no gradient flows into them). Stats:
      losses/policy   -mean(log pi(a|s) A), the paper's policy gradient as a loss
      losses/value    mean((V(s) - R)^2)
      losses/entropy  -mean(H(pi(.|s))), so a positive entropy_coef is a bonus
      losses/total    the minimised loss
    """
    advantages, returns = advantages.detach(), returns.detach()
    # grad J = sum_t grad log pi(a_t|s_t) A(s_t, a_t) (section 2.2), ascended by descending -J.
    policy_loss = -(dist.log_prob(actions) * advantages).mean()
    value_loss = (values - returns).pow(2).mean()
    entropy_loss = -dist.entropy().mean()
    loss = policy_loss + cfg.value_coef * value_loss + cfg.entropy_coef * entropy_loss
    stats = {"losses/policy": policy_loss.item(), "losses/value": value_loss.item(),
             "losses/entropy": entropy_loss.item(), "losses/total": loss.item()}
    return loss, stats


def concat_rollouts(rollouts: list[Rollout]) -> Rollout:
    """Join rollouts of the same T (and token length) along the env axis B."""
    if not rollouts:
        raise ValueError("concat_rollouts needs at least one rollout")
    fields = {}
    for f in dataclasses.fields(Rollout):
        arrays = [getattr(r, f.name) for r in rollouts]
        if f.name == "memory" and all(a is None for a in arrays):
            fields[f.name] = None  # a memoryless model's
            continue
        if any(a is None for a in arrays):
            raise ValueError(f"concat_rollouts: {f.name} is missing from some rollouts")
        axis = 0 if f.name in Rollout.PER_ENV else 1  # [B, ...] or [T, B, ...]
        shapes = {a.shape[:axis] + a.shape[axis + 1:] for a in arrays}  # every dim but B
        if len(shapes) > 1:
            raise ValueError(f"concat_rollouts: {f.name} shapes differ apart from B: "
                             f"{sorted(a.shape for a in arrays)}")
        fields[f.name] = np.concatenate(arrays, axis=axis)
    return Rollout(**fields)


def evaluate(model: nn.Module, rollout: Rollout, chunk: int | None = None, from_worker: bool = False,
             ) -> tuple[Categorical, torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """Run the model on a rollout -> (pi over [T, B], V [T, B] with grad, V(last obs) [B], and with
    use_memory the memory each chunk of `chunk` steps (default T: one chunk) started from, [C, B, K],
    else None).

    The non-recurrent part runs once over every step (and the B last observations); the LSTM runs
    over whole chunks (`common.rl.recurrence`). Each chunk starts from the rollout's memory at its
    start with `from_worker` (the worker's, rollout.memory [C, B, K]: all chunks in one call), else
    from where the one before it ended with the current weights (one call per chunk), the first
    from the worker's memory (zeros if it sent none).
    """
    T, B = rollout.num_steps, rollout.num_envs
    device = next(model.parameters()).device
    images, directions, tokens = (as_tensor(np.concatenate([a.reshape(T * B, *a.shape[2:]), last]), device) for a, last in
                                  ((rollout.images, rollout.last_images), (rollout.directions, rollout.last_directions),
                                   (rollout.tokens, rollout.last_tokens)))
    # T*B + B rows: every step, then the B last observations, in one batched call (a second one
    # just for V(last) cost a fifth of the update).
    x = model.encode(images, directions, model.encode_text(tokens))
    if not model.cfg.use_memory:
        dist, values = model.heads(x)
        return (Categorical(logits=dist.logits[:T * B].view(T, B, -1), validate_args=False), values[:T * B].view(T, B),
                values[T * B:].detach(), None)
    x, x_last = x[:T * B].view(T, B, -1), x[T * B:]
    dones = as_tensor(rollout.dones, device)
    length = chunk or T
    C = T // length
    sent = model.initial_memory(B).unsqueeze(0) if rollout.memory is None else as_tensor(rollout.memory, device)
    # Each chunk's last call runs one step further, into the step after it (after the last chunk:
    # the last observation): h there gives V(last), so that call needs no final state (a cheaper call).
    no_done = torch.zeros(1, dones.shape[1] * (C if from_worker else 1), dtype=torch.bool, device=device)
    if from_worker:
        if sent.shape[0] != C:
            raise ValueError(f"the rollout carries the memory of {sent.shape[0]} chunk starts, its chunks of "
                             f"{length} steps need {C}")
        after = torch.cat([x[length::length], x_last.unsqueeze(0)]).view(1, C * B, -1)  # the step after each chunk
        out, _ = lstm_sequences(model.memory_rnn, torch.cat([as_chunks(x, length), after]), sent.flatten(0, 1),
                                torch.cat([as_chunks(dones, length), no_done]), final=False)  # all chunks in one call
        h_last, out, starts = out[length, -B:], from_chunks(out[:length], B), sent
    else:
        memory, outs, starts = sent[0], [], []
        for c in range(0, T - length, length):  # a loop over chunks, not steps: each one call of the LSTM
            starts.append(memory)
            out, memory = lstm_sequences(model.memory_rnn, x[c:c + length], memory, dones[c:c + length])
            outs.append(out)
        starts.append(memory)
        out, _ = lstm_sequences(model.memory_rnn, torch.cat([x[T - length:], x_last.unsqueeze(0)]), memory,
                                torch.cat([dones[T - length:], no_done]), final=False)
        h_last, out, starts = out[length], torch.cat([*outs, out[:length]]), torch.stack(starts)
    dist, values = model.heads(model.after_memory(x, out))
    return dist, values, model.heads(model.after_memory(x_last, h_last))[1].detach(), starts


def update(model: nn.Module, optimizer: torch.optim.Optimizer, rollout: Rollout, cfg: A2CConfig,
           *, vtrace: bool = False) -> dict[str, float]:
    """One A2C update on a rollout (concat_rollouts joins several) -> stats.

    vtrace=True corrects for policy lag with the current policy as target. With use_memory the
    LSTM starts from the rollout's `memory`. Raises RuntimeError, before the step, if the
    gradient is not finite, with the model as it was before (batch norm's running statistics too).
    """
    buffers = [b.detach().clone() for b in model.buffers()]  # the forward pass moves batch norm's
    dist, values, last_value, _ = evaluate(model, rollout)
    device = values.device
    actions = as_tensor(rollout.actions, device).long()
    rewards = as_tensor(rollout.rewards, device) * cfg.reward_scale  # the learner's targets only: episodes report the env's
    dones = as_tensor(rollout.dones, device)
    stats = {}
    with torch.no_grad():
        if vtrace:
            behaviour_logp = as_tensor(rollout.logp, device)
            target_logp = dist.log_prob(actions)
            returns, advantages = _vtrace(behaviour_logp, target_logp, rewards, values, dones,
                                          last_value, cfg.gamma, cfg.vtrace_rho_bar,
                                          cfg.vtrace_c_bar, cfg.gae_lambda)
            ratios = torch.exp(target_logp - behaviour_logp)
            stats["charts/rho_mean"] = ratios.mean().item()
            stats["charts/rho_clipped_frac"] = (ratios > cfg.vtrace_rho_bar).float().mean().item()
        else:
            advantages, returns = gae(rewards, values, dones, last_value, cfg.gamma,
                                      cfg.gae_lambda)
    if cfg.normalize_advantages:
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    loss, loss_stats = a2c_loss(dist, values, actions, advantages, returns, cfg)
    optimizer.zero_grad()
    loss.backward()
    try:
        grad_norm = nn.utils.clip_grad_norm_(model.parameters(), cfg.max_grad_norm, error_if_nonfinite=True)
    except RuntimeError:
        put_back(model.buffers(), buffers)
        raise
    optimizer.step()
    stats.update(loss_stats)
    stats["charts/grad_norm"] = grad_norm.item()
    stats["charts/entropy"] = -loss_stats["losses/entropy"]
    stats["charts/value_mean"] = values.mean().item()
    return stats



ALGORITHM = Algorithm(A2CConfig, make_optimizer, update, vtrace=True)
