"""Acting with the latest weights: batched inference for workers and evaluation."""

from __future__ import annotations

import numpy as np
import torch

from common.rl.model import ACModel, ModelConfig, as_tensor, load_arrays, resolve_device
from common.wire import messages


class Policy:
    """The agent's model at one weights version, acting on numpy batches (no gradients).

    A mission is fixed for a whole episode, so the mission GRU's output is cached per distinct
    token row until the weights change. Change them only through `load`, `load_state_dict` or
    by assigning `model`: each of these empties the cache.
    """

    def __init__(self, cfg: ModelConfig, greedy: bool = False, seed: int = 0, device: str = "cpu"):
        self.device = resolve_device(device, "device")
        self.model = ACModel(cfg).eval()
        self.version = -1
        self.checksum = ""
        self.greedy = greedy
        self._gen = torch.Generator(device=self.device).manual_seed(seed)

    @property
    def model(self) -> ACModel:
        return self._model

    @model.setter
    def model(self, model: ACModel) -> None:
        self._model = model.to(self.device)
        self._state = self._model.state_dict()  # shares the model's storage: `load` copies into it
        self._missions: dict[bytes, torch.Tensor] = {}  # token row -> encode_text of it

    def load(self, weights: messages.Weights) -> None:
        """Adopt a decoded weights message (decode checked its checksum and every value); ValueError on a shape mismatch."""
        load_arrays(self.model, weights.params, self._state, check_finite=False)  # decode checked every value
        self._missions.clear()
        self.version = weights.version
        self.checksum = weights.checksum

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Adopt weights from a state_dict (the single-process reference, no wire in between)."""
        self.model.load_state_dict(state)
        self._missions.clear()

    def _encode_missions(self, tokens: np.ndarray) -> torch.Tensor:
        """uint8 [B, L] -> [B, text_hidden], the GRU run only on rows not seen at this version."""
        rows = [row.tobytes() for row in tokens]
        first = {row: i for i, row in reversed(list(enumerate(rows)))}  # row -> an index holding it
        new = [i for row, i in first.items() if row not in self._missions]
        if new:
            self._missions.update(zip([rows[i] for i in new], self.model.encode_text(as_tensor(tokens[new], self.device))))
        return torch.stack([self._missions[row] for row in rows])

    def initial_memory(self, n: int) -> np.ndarray | None:
        """The recurrent state of n episodes before their first step: zeros, or None for a memoryless model."""
        return self.model.initial_memory(n).cpu().numpy() if self.model.cfg.use_memory else None

    @torch.no_grad()
    def __call__(self, images: np.ndarray, directions: np.ndarray, tokens: np.ndarray, memory: np.ndarray | None = None,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """-> (actions uint8 [B], their log-probabilities float32 [B], the memory after the step).

        With use_memory, `memory` is the state before the step (None: zeros, a first step);
        without, it is ignored and None comes back."""
        state = as_tensor(memory, self.device) if memory is not None and self.model.cfg.use_memory else None
        x, state = self.model.features(as_tensor(images, self.device), as_tensor(directions, self.device),
                                       self._encode_missions(tokens), state)
        # The actor head only: acting needs neither the value nor a Categorical (a tenth of a call).
        logp = torch.log_softmax(self.model.actor(x), dim=1)
        if self.greedy:
            actions = logp.argmax(dim=1)
        else:
            actions = torch.multinomial(logp.exp(), 1, generator=self._gen).squeeze(1)
        return (actions.cpu().numpy().astype(np.uint8),
                logp.gather(1, actions.unsqueeze(1)).squeeze(1).cpu().numpy().astype(np.float32),
                None if state is None else state.cpu().numpy())
