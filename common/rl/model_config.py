"""The agent's options (`[model]`): sizes and architecture choices, validated on construction.

Apart from the model so that the view encoder (`common.rl.vision`) and the model both read it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal


def _vocab_size() -> int:
    from common.env.tokenizer import (
        VOCAB_SIZE,  # lazy: the tokenizer module is a sibling service's
    )

    return VOCAB_SIZE


def _n_types() -> int:
    from common.env.encoding import N_TYPES

    return N_TYPES


def _n_colors() -> int:
    from common.env.encoding import N_COLORS

    return N_COLORS


def _n_states() -> int:
    from common.env.encoding import N_STATES

    return N_STATES


@dataclass(frozen=True, kw_only=True)
class ModelConfig:
    """Sizes of the agent. Defaults follow torch-ac's MiniGrid model where the paper is silent."""

    vocab_size: int = field(default_factory=_vocab_size)
    """Number of token ids, PAD (0) included; default `common.env.tokenizer.VOCAB_SIZE`."""
    n_types: int = field(default_factory=_n_types)
    """Number of object-type ids in image channel 0; default `common.env.encoding.N_TYPES`."""
    n_colors: int = field(default_factory=_n_colors)
    """Number of colour ids in image channel 1; default `common.env.encoding.N_COLORS`."""
    n_states: int = field(default_factory=_n_states)
    """Number of state ids in image channel 2; default `common.env.encoding.N_STATES`."""
    cell_embedding_dim: int = 8
    """Embedding size of each of a cell's type, colour and state (BabyAI 128)."""
    cell_embedding: Literal["concat", "bow"] = "concat"
    """How a cell's three embeddings make the conv's input: concat puts them side by side (3x
    cell_embedding_dim channels); bow sums them (BabyAI 1.1's bag of words: one embedding per
    (channel, value), cell_embedding_dim channels)."""
    conv_stem: Literal["lowpool", "endpool"] = "lowpool"
    """lowpool: torch-ac's 2x2 convs, a 2x2 max-pool after the first (7x7 -> 1x1); endpool: BabyAI
    1.1's 3x3 convs with padding 1 (the map stays 7x7), one max-pool over the map at the end."""
    conv_channels: tuple[int, ...] = (16, 32, 64)
    """Output channels of the stem's conv layers: three with lowpool, one or more with endpool
    (BabyAI (128, 128)). The last is the image's width, that of the FiLM blocks too."""
    conv_norm: Literal["none", "batch", "layer"] = "none"
    """batch: batch norm after every conv of the stem and of the FiLM blocks (BabyAI). The learner
    normalises by each batch's statistics, workers and evaluations (eval mode) by the running ones
    that come with the weights: the acting policy is not exactly the one trained. layer: each
    observation's map normalised over its channels and cells (GroupNorm with one group), in the same
    places: the same function when acting and training, and the residual FiLM blocks' activations
    stay bounded (without a norm they grew to 10^4 and saturated the memory's gates)."""
    word_embedding_dim: int = 32
    """Embedding size of a mission token."""
    text_hidden: int = 128
    """Hidden size of the mission GRU."""
    direction_embedding_dim: int = 8
    """Embedding size of the agent's direction (4 values)."""
    hidden: int = 64
    """Hidden size of the actor and of the critic fully connected heads."""
    use_memory: bool = False
    """Run a one-layer LSTM over the joint embedding (beyond the paper, which is memoryless)."""
    memory_size: int = 128
    """LSTM hidden size; the memory tensor is [B, 2 * memory_size] (h and c side by side)."""
    memory_skip: bool = False
    """With use_memory, the actor and the critic read the LSTM's input (the joint embedding) beside
    its output: what the memoryless model sees reaches them without passing the memory's gates."""
    film: bool = False
    """Condition the stem's conv layers after the first (the second and third with lowpool) on the
    mission (FiLM, Perez et al. 2018): the mission's GRU state scales and shifts their channels
    before the ReLU, so the view is encoded for what the mission asks. Beyond the paper, which
    only concatenates."""
    film_blocks: int = 0
    """BabyAI 1.1's FiLM blocks after the stem, at the image's width (BabyAI 2): conv 3x3, norm,
    ReLU, conv 3x3, FiLM from the mission, norm, ReLU (common/rl/vision.py's FiLMBlock)."""
    film_residual: bool = True
    """Add each FiLM block's input to its output (BabyAI's `res`; false is its bow_endpool)."""
    n_actions: int = 5
    """turn_left, turn_right, move_forward, toggle, pickup."""

    def __post_init__(self) -> None:
        for name in ("vocab_size", "n_types", "n_colors", "n_states", "cell_embedding_dim",
                     "word_embedding_dim", "text_hidden", "direction_embedding_dim", "hidden",
                     "memory_size", "n_actions"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"ModelConfig.{name} must be an integer >= 1, got {value!r}")
        for name in ("use_memory", "memory_skip", "film", "film_residual"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"ModelConfig.{name} must be true or false, got {getattr(self, name)!r}")
        for name, allowed in (("cell_embedding", ("concat", "bow")), ("conv_stem", ("lowpool", "endpool")),
                              ("conv_norm", ("none", "batch", "layer"))):
            if getattr(self, name) not in allowed:
                raise ValueError(f"ModelConfig.{name} must be one of {', '.join(allowed)}, got {getattr(self, name)!r}")
        channels = self.conv_channels
        if (not isinstance(channels, tuple) or not channels
                or any(isinstance(c, bool) or not isinstance(c, int) or c < 1 for c in channels)):
            raise ValueError(f"ModelConfig.conv_channels must be a tuple of integers >= 1, got {channels!r}")
        if self.conv_stem == "lowpool" and len(channels) != 3:
            raise ValueError(f"ModelConfig.conv_channels must be three integers >= 1 with conv_stem = lowpool "
                             f"(its map is 1x1 after the third conv), got {channels!r}")
        if self.film and len(channels) < 2:
            raise ValueError(f"ModelConfig.film conditions the stem's convs after the first: conv_channels "
                             f"must have two or more, got {channels!r}")
        if isinstance(self.film_blocks, bool) or not isinstance(self.film_blocks, int) or self.film_blocks < 0:
            raise ValueError(f"ModelConfig.film_blocks must be an integer >= 0, got {self.film_blocks!r}")
        if self.memory_skip and not self.use_memory:
            raise ValueError("ModelConfig.memory_skip = true needs use_memory = true (it skips the memory)")
        if not self.film_residual and self.film_blocks == 0:
            raise ValueError("ModelConfig.film_residual = false needs film_blocks >= 1 (it is the FiLM blocks' skip)")
