"""Which loss term drives the preset's gradient norm: the PPO loss of one rollout at a checkpoint,
each term's gradient norm apart (policy, value_coef * value, entropy_coef * entropy), per parameter group."""
import sys, torch, numpy as np
from common.agent.training import load_model
from common.agent.policy import Policy
from common.rl.model import ModelConfig
from common.rl.rollout import EnvSlots, collect
from common.rl.a2c import evaluate, gae
from common.rl.ppo import PPOConfig, ppo_loss
from common.rl.model import as_tensor
from common.rl.recurrence import lstm_sequences
torch.set_num_threads(1)
ckpt, subtask = sys.argv[1], sys.argv[2]
model, version, frames = load_model(ckpt, ModelConfig())
cfg = PPOConfig(lr=1e-4, adam_eps=1e-5, gamma=0.99, gae_lambda=0.99, entropy_coef=0.01, value_coef=0.5, max_grad_norm=0.5,
                clip_eps=0.2, clip_value=True, epochs=4, minibatch_size=1280, frames_per_env=40, recurrence=20,
                chunk_memory="worker", reward_scale=20.0, normalize_advantages=False)
policy = Policy(model.cfg, seed=1); policy.model = model
slots = EnvSlots(32, subtask, seed=123)
memory = policy.initial_memory(32)
for _ in range(3):  # warm the memories and episodes up
    rollout, _, memory = collect(slots, policy, 40, memory, 20)
rollout, _, memory = collect(slots, policy, 40, memory, 20)
model.train()
R, T, B = 20, 40, 32
with torch.no_grad():
    _, old_values, last_value, starts = evaluate(model, rollout, R, from_worker=True)
images, directions, tokens, actions, rewards, dones, old_logp = (as_tensor(a, "cpu") for a in (
    rollout.images, rollout.directions, rollout.tokens, rollout.actions, rollout.rewards, rollout.dones, rollout.logp))
adv, ret = gae(rewards * cfg.reward_scale, old_values, dones, last_value, cfg.gamma, cfg.gae_lambda)
chunks = torch.arange((T // R) * B)
env = chunks % B
t = (chunks // B) * R + torch.arange(R).unsqueeze(1)
def terms():
    x = model.encode(images[t, env].flatten(0, 1), directions[t, env].flatten(0, 1),
                     model.encode_text(tokens[t, env].flatten(0, 1))).view(R, len(chunks), -1)
    x, _ = lstm_sequences(model.memory_rnn, x, starts[chunks // B, env], dones[t, env], final=False)
    dist, values = model.heads(x)
    _, stats = ppo_loss(dist, values, actions[t, env].long(), old_logp[t, env], old_values[t, env], adv[t, env], ret[t, env], cfg)
    logp = dist.log_prob(actions[t, env].long())
    ratio = (logp - old_logp[t, env]).exp()
    a = adv[t, env]
    pol = -torch.min(ratio * a, ratio.clamp(0.8, 1.2) * a).mean()
    vl = (values - ret[t, env]).pow(2)
    clipped = old_values[t, env] + (values - old_values[t, env]).clamp(-0.2, 0.2)
    vl = torch.max(vl, (clipped - ret[t, env]).pow(2)).mean()
    ent = -dist.entropy().mean()
    return {"policy": pol, "value": cfg.value_coef * vl, "entropy": cfg.entropy_coef * ent}
groups = {}
for name, _ in model.named_parameters():
    g = name.split(".")[0]
    groups.setdefault(g, []).append(name)
params = dict(model.named_parameters())
print(f"{ckpt} at {frames:,} frames; rewards>0 in the rollout: {int((rewards > 0).sum())}; |adv| mean {adv.abs().mean():.3f}; "
      f"returns mean {ret.mean():.2f}; values mean {old_values.mean():.2f}")
total = None
for term in ("policy", "value", "entropy", "all"):
    model.zero_grad()
    ts = terms()
    loss = sum(ts.values()) if term == "all" else ts[term]
    loss.backward()
    norms = {g: float(sum(float(params[n].grad.pow(2).sum()) for n in names if params[n].grad is not None)) ** 0.5 for g, names in groups.items()}
    full = float(torch.sqrt(sum(p.grad.pow(2).sum() for p in model.parameters() if p.grad is not None)))
    top = sorted(norms.items(), key=lambda kv: -kv[1])[:4]
    print(f"{term:8s} loss {float(loss):8.4f}  grad norm {full:8.3f}  top: " + ", ".join(f"{g} {v:.3f}" for g, v in top))
