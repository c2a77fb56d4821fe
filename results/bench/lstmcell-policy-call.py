import time, numpy as np, torch, sys
torch.set_num_threads(1)
from common.rl.model import ACModel, ModelConfig
from common.agent.policy import Policy
from common.rl import model as M
cfg = ModelConfig(use_memory=True)
pol = Policy(cfg)
B = int(sys.argv[1]) if len(sys.argv) > 1 else 32
rng = np.random.default_rng(0)
images = rng.integers(0, 5, (B, 7, 7, 3)).astype(np.uint8)
dirs = rng.integers(0, 4, B).astype(np.int64)
tokens = np.zeros((B, 12), np.uint8); tokens[:, :5] = rng.integers(1, 30, (B, 5))
mem = pol.initial_memory(B)
new = M.ACModel.features
def old(self, images, directions, text, memory=None):
    x = self.encode(images, directions, text)
    if memory is None: memory = self.initial_memory(x.shape[0])
    h, c = (m.unsqueeze(0).contiguous() for m in memory.chunk(2, dim=1))
    out, (h, c) = self.memory_rnn(x.unsqueeze(0), (h, c))
    return out[0], torch.cat([h[0], c[0]], dim=1)
def t(n=500):
    for _ in range(50): pol(images, dirs, tokens, mem)
    t0 = time.perf_counter()
    for _ in range(n): pol(images, dirs, tokens, mem)
    return (time.perf_counter() - t0) / n * 1e6
res = {"old": [], "new": []}
for _ in range(5):
    M.ACModel.features = old; res["old"].append(t())
    M.ACModel.features = new; res["new"].append(t())
for k, v in res.items(): print(k, f"median {sorted(v)[2]:.0f} us per call of {B}", [round(x) for x in v])
