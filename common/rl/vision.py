"""The agent's view encoder: a symbolic 7x7x3 view (and the mission, with FiLM) -> one vector.

The paper's CNN is torch-ac's MiniGrid one; the options (ModelConfig) add BabyAI 1.1's
`bow_endpool_res` (Hui et al. 2020; mila-iqia/babyai, babyai/model.py):
- `cell_embedding`: a cell's type, colour and state embeddings side by side (concat) or summed
  (bow, BabyAI's bag of words: one embedding per (channel, value));
- `conv_stem`: 2x2 convs with a 2x2 max-pool after the first (lowpool, torch-ac) or 3x3 convs
  with padding 1 that keep the 7x7 map, max-pooled once at the end (endpool, BabyAI);
- `conv_norm`: batch norm after every conv (BabyAI), each observation's layer norm, or none;
- `film`: FiLM on the stem's convs after the first; `film_blocks`: BabyAI's FiLM blocks after
  the stem, residual (`film_residual`) or not.

ACModel subclasses ImageEncoder so that these layers are the model's own attributes: the
default model keeps its parameter names (type_embedding.weight, image_conv.0.weight, film.0.weight),
so its weights on the wire and in checkpoints are unchanged.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from common.rl.model_config import ModelConfig


def film_layer(text_hidden: int, channels: int) -> nn.Linear:
    """The mission -> one (scale, shift) pair per channel. Zero weights and bias: a FiLMed layer
    starts as its unconditioned self, x * (1 + 0) + 0."""
    layer = nn.Linear(text_hidden, 2 * channels)
    nn.init.zeros_(layer.weight)
    nn.init.zeros_(layer.bias)
    return layer


def modulate(x: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """FiLM (Perez et al. 2018): gamma(mission) * x + beta(mission) per channel of x [B, C, H, W],
    from a `film_layer`'s output [B, 2C], with gamma = 1 + its first half."""
    scale, shift = params[..., None, None].chunk(2, dim=1)  # B x C x 1 x 1 each
    return x * (1 + scale) + shift


def batch_norm(channels: int) -> nn.BatchNorm2d:
    """BatchNorm2d without its int64 count of batches (read only with momentum=None): weights travel as
    float32 arrays. Its running mean and variance travel with them, so workers, in eval mode,
    normalise by the learner's running statistics while the learner trains on each batch's."""
    norm = nn.BatchNorm2d(channels)
    norm.register_buffer("num_batches_tracked", None)
    return norm


def norm_layer(kind: str, channels: int) -> nn.Module:
    """The norm after a conv: batch norm, a layer norm of each observation's map (one group), or none."""
    if kind == "batch":
        return batch_norm(channels)
    return nn.GroupNorm(1, channels) if kind == "layer" else nn.Identity()


def stem_layers(cfg: ModelConfig) -> list[nn.Module]:
    """The conv stem as one flat list: with the defaults torch-ac's MiniGrid CNN (7x7 -> conv 6x6 ->
    pool 3x3 -> conv 2x2 -> conv 1x1), its convs at image_conv.0, .3 and .5 as they always were."""
    kernel, padding = (2, 0) if cfg.conv_stem == "lowpool" else (3, 1)
    width = cfg.cell_embedding_dim * (3 if cfg.cell_embedding == "concat" else 1)
    layers: list[nn.Module] = []
    for i, channels in enumerate(cfg.conv_channels):
        layers.append(nn.Conv2d(width, channels, kernel, padding=padding))
        if cfg.conv_norm != "none":
            layers.append(norm_layer(cfg.conv_norm, channels))
        layers.append(nn.ReLU())
        if cfg.conv_stem == "lowpool" and i == 0:
            layers.append(nn.MaxPool2d(2))
        width = channels
    return layers


class FiLMBlock(nn.Module):
    """BabyAI 1.1's FiLM block at one width: conv 3x3, norm, ReLU, conv 3x3, FiLM from the mission,
    norm, ReLU (the order of babyai/model.py's FiLM), plus the block's input when residual."""

    def __init__(self, text_hidden: int, channels: int, norm: str, residual: bool):
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.norm1 = norm_layer(norm, channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)
        self.norm2 = norm_layer(norm, channels)
        self.film = film_layer(text_hidden, channels)
        self.residual = residual

    def forward(self, x: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        h = F.relu(self.norm1(self.conv1(x)))
        h = F.relu(self.norm2(modulate(self.conv2(h), self.film(text))))
        return h + x if self.residual else h


class ImageEncoder(nn.Module):
    """The cell embeddings, the conv stem and the FiLM layers of `cfg`, and `encode_image`."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        # Each cell's (type, colour, state) ids are categories, not magnitudes: embed each one
        # (as BabyAI does) rather than feed torch-ac's raw ids as floats. On MiniGrid-Fetch-6x6-N2,
        # 250K frames, 2 seeds, the mean return of the last 200 episodes was 0.61 vs 0.56 float:
        # a small edge, for ~1.5K extra parameters and ~0.2 ms per B=16 forward.
        self.type_embedding = nn.Embedding(cfg.n_types, cfg.cell_embedding_dim)
        self.color_embedding = nn.Embedding(cfg.n_colors, cfg.cell_embedding_dim)
        self.state_embedding = nn.Embedding(cfg.n_states, cfg.cell_embedding_dim)
        # Where each channel's ids start in the three tables stacked (see encode_image); not
        # saved: the weights on the wire and in checkpoints stay the three tables.
        self.register_buffer("cell_offsets", torch.tensor([0, cfg.n_types, cfg.n_types + cfg.n_colors]), persistent=False)
        self.image_conv = nn.Sequential(*stem_layers(cfg))
        if cfg.film:
            self.film = nn.ModuleList(film_layer(cfg.text_hidden, c) for c in cfg.conv_channels[1:])
        self.film_blocks = nn.ModuleList(
            FiLMBlock(cfg.text_hidden, cfg.conv_channels[-1], cfg.conv_norm, cfg.film_residual)
            for _ in range(cfg.film_blocks))

    def encode_image(self, images: torch.Tensor, text: torch.Tensor | None = None) -> torch.Tensor:
        """uint8 [B, 7, 7, 3] (and with film or film_blocks the missions' `encode_text` [B, text_hidden]) -> [B, conv_channels[-1]]."""
        # The three lookups (type, colour, state) as one index_select into the tables stacked:
        # its backward (index_add) took 0.8 ms per 165-observation update against 2.1 ms for three
        # embedding backwards, a tenth of the learner's update. The ids are in range (the learner
        # checks each trajectory on arrival), so no channel reads into another's table.
        table = torch.cat([self.type_embedding.weight, self.color_embedding.weight, self.state_embedding.weight])
        ids = images.long() + self.cell_offsets  # B x 7 x 7 x 3
        cells = table.index_select(0, ids.flatten())
        if self.cfg.cell_embedding == "bow":
            cells = cells.view(*ids.shape, -1).sum(3)  # B x 7 x 7 x E: BabyAI's bag of words
        else:
            cells = cells.view(*ids.shape[:-1], -1)  # B x 7 x 7 x 3E
        x = self._stem(cells.permute(0, 3, 1, 2), text)  # B x C x h x w
        for block in self.film_blocks:
            x = block(x, text)
        # The max over what is left of the map: 1x1 after lowpool (the value itself), 7x7 after
        # endpool (BabyAI's end pool; no ReLU after it: every path ends in one, x >= 0).
        return x.amax(dim=(2, 3))  # B x C

    def _stem(self, x: torch.Tensor, text: torch.Tensor | None) -> torch.Tensor:
        if not self.cfg.film:
            return self.image_conv(x)
        convs = 0  # convs passed so far: FiLM goes before the ReLU of the second and later ones
        for layer in self.image_conv:
            if isinstance(layer, nn.ReLU) and convs >= 2:
                x = modulate(x, self.film[convs - 2](text))
            x = layer(x)
            convs += isinstance(layer, nn.Conv2d)
        return x
