"""Whether a checkpoint's trunk still tells observations apart: the spread across one rollout's steps of the
image features, the LSTM's input and output, and how many LSTM gates sit saturated."""
import sys, torch
from common.agent.training import load_model
from common.agent.policy import Policy
from common.rl.model import ModelConfig, as_tensor
from common.rl.rollout import EnvSlots, collect
torch.set_num_threads(1)
model, version, frames = load_model(sys.argv[1], ModelConfig())
policy = Policy(model.cfg, seed=1); policy.model = model
slots = EnvSlots(32, sys.argv[2], seed=123)
rollout, _, _ = collect(slots, policy, 40, policy.initial_memory(32), 20)
with torch.no_grad():
    images = as_tensor(rollout.images.reshape(-1, 7, 7, 3), "cpu")
    dirs = as_tensor(rollout.directions.reshape(-1), "cpu")
    text = model.encode_text(as_tensor(rollout.tokens.reshape(-1, rollout.tokens.shape[-1]), "cpu"))
    img = model.encode_image(images, text)
    x = model.encode(images, dirs, text)
    _, mem = model.features(images, dirs, text, torch.zeros(len(images), 2 * model.cfg.memory_size))
    h = mem[:, :model.cfg.memory_size]  # the LSTM's own output (with memory_skip the heads read it beside x)
    lstm = model.memory_rnn
    gates = x @ lstm.weight_ih_l0.T + lstm.bias_ih_l0 + lstm.bias_hh_l0
    sat = (gates.abs() > 15).float().mean()
print(f"{sys.argv[1]} at {frames:,} frames, {len(images)} observations of {sys.argv[2]}:")
for name, v in (("image features", img), ("LSTM input", x), ("LSTM output h", h)):
    print(f"  {name:15s} std across steps, mean over units {float(v.std(0).mean()):.4f}; units never nonzero "
          f"{int((v.abs().max(0).values == 0).sum())} of {v.shape[1]}; |max| {float(v.abs().max()):.2f}")
print(f"  LSTM gate pre-activations beyond +-15 (saturated in float32): {float(sat):.1%}")
