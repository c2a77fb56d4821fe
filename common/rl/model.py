"""The agent (paper section 2.2, figure 2): mission GRU + view CNN -> actor and critic heads.

`ACModel.forward` returns a `Categorical` and a value, so algorithms only call `sample`,
`log_prob` and `entropy` (as in torch-ac). Weights travel over the wire as the ordered float32
arrays of `parameters_to_arrays`; `load_arrays` is the only way back in and checks everything.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.distributions import Categorical

from common.rl.model_config import ModelConfig
from common.rl.vision import ImageEncoder

N_DIRECTIONS = 4  # minigrid: 0 right, 1 down, 2 left, 3 up


def _layer_init(layer: nn.Linear, std: float) -> nn.Linear:
    # Orthogonal weights, zero bias (CleanRL); std 0.01 on the policy output starts near uniform.
    nn.init.orthogonal_(layer.weight, std)
    nn.init.zeros_(layer.bias)
    return layer


class ACModel(ImageEncoder):
    """Actor-critic over (7x7x3 symbolic view, direction, mission tokens)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__(cfg)  # the view encoder's layers and encode_image (common/rl/vision.py)
        self.direction_embedding = nn.Embedding(N_DIRECTIONS, cfg.direction_embedding_dim)
        self.word_embedding = nn.Embedding(cfg.vocab_size, cfg.word_embedding_dim, padding_idx=0)
        self.text_rnn = nn.GRU(cfg.word_embedding_dim, cfg.text_hidden, batch_first=True)

        joint_size = cfg.conv_channels[-1] + cfg.text_hidden + cfg.direction_embedding_dim
        if cfg.use_memory:
            # nn.LSTM, not LSTMCell: the learner runs whole sequences in one call (common.rl.recurrence).
            self.memory_rnn = nn.LSTM(joint_size, cfg.memory_size)
            self.register_load_state_dict_pre_hook(_lstm_cell_names)
            joint_size = cfg.memory_size + (joint_size if cfg.memory_skip else 0)
        # "projected by a fully-connected layer respectively to output the actor's and the
        # critic's prediction" (section 2.2).
        self.actor = nn.Sequential(
            _layer_init(nn.Linear(joint_size, cfg.hidden), 2**0.5), nn.Tanh(),
            _layer_init(nn.Linear(cfg.hidden, cfg.n_actions), 0.01),
        )
        self.critic = nn.Sequential(
            _layer_init(nn.Linear(joint_size, cfg.hidden), 2**0.5), nn.Tanh(),
            _layer_init(nn.Linear(cfg.hidden, 1), 1.0),
        )

    def initial_memory(self, batch: int) -> torch.Tensor:
        """Zero LSTM state [batch, 2 * memory_size] (h then c)."""
        return torch.zeros(batch, 2 * self.cfg.memory_size, device=self.actor[0].weight.device)

    def encode_text(self, tokens: torch.Tensor) -> torch.Tensor:
        """int [B, L], right-padded with PAD=0 -> GRU state after the last real token [B, H]."""
        # A mission is fixed for a whole episode, so a T*B learner batch holds few distinct
        # ones: run the GRU once per distinct mission (a third off a 160-frame update).
        # Distinct rows by numpy on a byte view of each row: torch.unique(dim=0) costs ~1 ms for
        # 160 rows (a C++ loop over rows), this ~20 us.
        rows = np.ascontiguousarray(tokens.cpu().numpy()).view(np.dtype((np.void, tokens.shape[1] * tokens.element_size())))
        _, first, inverse = np.unique(rows.ravel(), return_index=True, return_inverse=True)
        first, inverse = torch.from_numpy(first).to(tokens.device), torch.from_numpy(inverse).to(tokens.device)
        missions = tokens[first].long()  # U x L
        lengths = (missions != 0).sum(dim=1)  # U
        if bool((lengths == 0).any()):
            raise ValueError("every mission must have at least one non-PAD token")
        missions = missions[:, : int(lengths.max())]  # drop columns that are PAD in every row
        outputs, _ = self.text_rnn(self.word_embedding(missions))  # U x L' x H
        # The GRU is causal, so its output at the last real token has never seen a PAD.
        last = (lengths - 1).view(-1, 1, 1).expand(-1, 1, outputs.shape[2])
        return outputs.gather(1, last).squeeze(1)[inverse]  # U x H -> B x H

    def forward(self, images: torch.Tensor, directions: torch.Tensor, tokens: torch.Tensor,
                memory: torch.Tensor | None = None,
                ) -> tuple[Categorical, torch.Tensor, torch.Tensor | None]:
        """images uint8 [B,7,7,3], directions int [B], tokens int [B,L] -> (pi, V [B], memory)."""
        return self.forward_encoded(images, directions, self.encode_text(tokens), memory)

    def forward_encoded(self, images: torch.Tensor, directions: torch.Tensor, text: torch.Tensor,
                        memory: torch.Tensor | None = None,
                        ) -> tuple[Categorical, torch.Tensor, torch.Tensor | None]:
        """`forward` with the missions already through `encode_text` (text [B, text_hidden])."""
        x, memory = self.features(images, directions, text, memory)
        return (*self.heads(x), memory)

    def heads(self, x: torch.Tensor) -> tuple[Categorical, torch.Tensor]:
        """Joint features [..., F] -> (pi over [...], V [...]): the actor and the critic, over any batch shape."""
        # validate_args=False: the logits come from the net; the check costs ~50 us per call.
        return Categorical(logits=self.actor(x), validate_args=False), self.critic(x).squeeze(-1)

    def after_memory(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """What the heads read from the LSTM's input x [..., F] and output h [..., H]: h, or with
        memory_skip both side by side."""
        return torch.cat([h, x], dim=-1) if self.cfg.memory_skip else h

    def encode(self, images: torch.Tensor, directions: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        """The non-recurrent joint embedding [B, F]: the view's conv, the mission's text, the direction's
        embedding side by side; with use_memory, the LSTM's input at each step."""
        return torch.cat([self.encode_image(images, text), text, self.direction_embedding(directions.long())], dim=1)

    def features(self, images: torch.Tensor, directions: torch.Tensor, text: torch.Tensor,
                 memory: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """One step: the joint embedding the actor and the critic read (after the LSTM with use_memory),
        and the memory after the step [B, 2 * memory_size] (None without use_memory)."""
        x = self.encode(images, directions, text)
        if not self.cfg.use_memory:
            return x, None
        if memory is None:
            memory = self.initial_memory(x.shape[0])
        h, c = memory.chunk(2, dim=1)
        # One step of the nn.LSTM's weights through the fused cell: the same numbers in about half
        # the time of an nn.LSTM call on a worker's batch (whole sequences go through nn.LSTM).
        lstm = self.memory_rnn
        h, c = torch.lstm_cell(x, (h.contiguous(), c.contiguous()), lstm.weight_ih_l0, lstm.weight_hh_l0,
                               lstm.bias_ih_l0, lstm.bias_hh_l0)
        return self.after_memory(x, h), torch.cat([h, c], dim=1)


def _lstm_cell_names(module, state_dict, prefix, *_) -> None:
    """Checkpoints from before the memory was an nn.LSTM name its LSTMCell's tensors (the same
    shapes, the same gate order) without nn.LSTM's `_l0`: rename them on load."""
    for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
        old = f"{prefix}memory_rnn.{name}"
        if old in state_dict:
            state_dict[f"{old}_l0"] = state_dict.pop(old)


def resolve_device(spec: str, where: str) -> torch.device:
    """A torch device from its name ("cpu", "cuda", "cuda:1", "mps"), or ValueError naming `where`
    when torch does not know it or this machine does not have it."""
    try:
        device = torch.device(spec)
    except (RuntimeError, TypeError):
        raise ValueError(f"{where} must be a torch device such as cpu, cuda or cuda:0; got {spec!r}") from None
    present = {"cpu": lambda: True, "cuda": lambda: torch.cuda.is_available() and (device.index or 0) < torch.cuda.device_count(),
               "mps": lambda: torch.backends.mps.is_available()}
    if device.type not in present:
        raise ValueError(f"{where} must be a cpu, cuda or mps device; got {spec!r}")
    if not present[device.type]():
        raise ValueError(f"{where} is {spec!r}, but this machine has no such device (torch {torch.__version__})")
    return device


def as_tensor(a: np.ndarray, device: torch.device) -> torch.Tensor:
    """A numpy batch as a tensor on `device` (shares the memory on the CPU, no copy)."""
    return torch.from_numpy(a).to(device, non_blocking=True)


def parameters_to_arrays(model: nn.Module) -> dict[str, np.ndarray]:
    """The state_dict as float32 numpy copies, in state_dict order (the wire format of weights)."""
    return {name: t.detach().cpu().numpy().astype(np.float32, copy=True)
            for name, t in model.state_dict().items()}


def load_arrays(model: nn.Module, arrays: dict[str, np.ndarray], state: dict[str, torch.Tensor] | None = None, *,
                check_finite: bool = True) -> None:
    """Load arrays from `parameters_to_arrays` into model; ValueError names the first mismatch.

    Checks names (same set), then each array's shape and dtype (float32) exactly, and that every
    value is finite (unless the caller has: a decoded weights message), before touching the
    model: a bad message never half-loads. `state` is the model's `state_dict()` when the caller
    keeps one (its tensors share the model's storage): making it costs a third of a load.
    """
    expected = model.state_dict() if state is None else state
    for name in expected:
        if name not in arrays:
            raise ValueError(f"weights: missing parameter {name!r}")
    for name in arrays:
        if name not in expected:
            raise ValueError(f"weights: unexpected parameter {name!r}")
    for name, target in expected.items():
        array = arrays[name]
        if not isinstance(array, np.ndarray):
            raise ValueError(f"weights: {name!r} is a {type(array).__name__}, not a numpy array")
        if array.shape != tuple(target.shape):
            raise ValueError(
                f"weights: {name!r} has shape {array.shape}, expected {tuple(target.shape)}")
        if array.dtype != np.float32:
            raise ValueError(f"weights: {name!r} has dtype {array.dtype}, expected float32")
        if check_finite and not np.isfinite(array).all():
            raise ValueError(f"weights: {name!r} has non-finite values")
    # Copy into the state_dict's tensors (they share storage with the model): load_state_dict
    # would cost 0.7 ms a call in hooks and checks done above. Arrays decoded from the wire are
    # read-only views, which torch.from_numpy warns on: on the CPU numpy copies them in one pass.
    with torch.no_grad():
        for name, target in expected.items():
            if target.device.type == "cpu":
                np.copyto(target.numpy(), arrays[name])
            else:
                target.copy_(torch.from_numpy(np.array(arrays[name])))
