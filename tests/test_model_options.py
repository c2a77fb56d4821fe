"""The view encoder's options (BabyAI 1.1's bow_endpool_res): what each changes, and that the defaults do not."""

import tomllib
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from common.rl.model import ACModel, ModelConfig, load_arrays, parameters_to_arrays
from common.rl.vision import FiLMBlock
from common.runtime.config import ConfigError, build
from tests.test_model import SIZES, make_obs

ROOT = Path(__file__).resolve().parents[1]

# The BabyAI 1.1 model (bow_endpool_res) in this project's options, at BabyAI's widths.
BABYAI = dict(cell_embedding="bow", cell_embedding_dim=128, conv_stem="endpool", conv_channels=(128, 128),
              conv_norm="batch", film_blocks=2, word_embedding_dim=128, text_hidden=128, memory_size=128)
# The same at a width the tests run fast.
SMALL = {**SIZES, **BABYAI, "cell_embedding_dim": 16, "conv_channels": (16, 16), "word_embedding_dim": 16, "text_hidden": 16,
         "memory_size": 16}

# Today's model (ModelConfig(**SIZES)): names and shapes of its weights, on the wire and in checkpoints.
DEFAULT_SHAPES = [
    ("type_embedding.weight", (20, 8)), ("color_embedding.weight", (8, 8)), ("state_embedding.weight", (3, 8)),
    ("image_conv.0.weight", (16, 24, 2, 2)), ("image_conv.0.bias", (16,)),
    ("image_conv.3.weight", (32, 16, 2, 2)), ("image_conv.3.bias", (32,)),
    ("image_conv.5.weight", (64, 32, 2, 2)), ("image_conv.5.bias", (64,)),
    ("direction_embedding.weight", (4, 8)), ("word_embedding.weight", (40, 32)),
    ("text_rnn.weight_ih_l0", (384, 32)), ("text_rnn.weight_hh_l0", (384, 128)),
    ("text_rnn.bias_ih_l0", (384,)), ("text_rnn.bias_hh_l0", (384,)),
    ("actor.0.weight", (64, 200)), ("actor.0.bias", (64,)), ("actor.2.weight", (5, 64)), ("actor.2.bias", (5,)),
    ("critic.0.weight", (64, 200)), ("critic.0.bias", (64,)), ("critic.2.weight", (1, 64)), ("critic.2.bias", (1,)),
]
FILM_SHAPES = [("film.0.weight", (64, 128)), ("film.0.bias", (64,)), ("film.1.weight", (128, 128)), ("film.1.bias", (128,))]


def shapes(model: nn.Module) -> list[tuple[str, tuple[int, ...]]]:
    return [(name, tuple(t.shape)) for name, t in model.state_dict().items()]


def embedded(model: ACModel, images: torch.Tensor, combine) -> torch.Tensor:
    """The conv stem's input from three separate nn.Embedding lookups, `combine`d: B x C x 7 x 7."""
    ids = images.long()
    parts = [model.type_embedding(ids[..., 0]), model.color_embedding(ids[..., 1]), model.state_embedding(ids[..., 2])]
    return combine(parts).permute(0, 3, 1, 2)


def test_the_default_model_keeps_its_weights_names_and_shapes():
    assert shapes(ACModel(ModelConfig(**SIZES))) == DEFAULT_SHAPES
    film = shapes(ACModel(ModelConfig(**SIZES, film=True)))
    assert film == DEFAULT_SHAPES[:9] + FILM_SHAPES + DEFAULT_SHAPES[9:]


def test_config_files_load_and_mean_the_model_they_meant():
    # Every [model] table of the sweeps and configs that names none of these options predates them:
    # built, each is today's model, film = true still the FiLM on conv 2 and 3. (A table that sets
    # conv_channels asks for other widths, so it is not today's model by design.)
    new = {"cell_embedding", "conv_stem", "conv_norm", "film_blocks", "film_residual", "conv_channels"}
    def model_tables(data):
        for key, value in data.items():
            if isinstance(value, dict):
                yield from ([value] if key == "model" else model_tables(value))

    files = sorted((ROOT / "configs").rglob("*.toml"))  # the presets, bench configs and sweep files
    tables = [t for path in files for t in model_tables(tomllib.loads(path.read_text())) if not new & set(t)]
    assert any(t.get("film") for t in tables)
    for table in tables:
        cfg = build(ModelConfig, {**table, **SIZES}, "model")
        assert (cfg.cell_embedding, cfg.conv_stem, cfg.conv_channels, cfg.conv_norm, cfg.film_blocks) == (
            "concat", "lowpool", (16, 32, 64), "none", 0)
        names = [n for n, _ in shapes(ACModel(cfg)) if not n.startswith(("memory_rnn", "actor", "critic"))]
        expected = DEFAULT_SHAPES[:9] + (FILM_SHAPES if cfg.film else []) + DEFAULT_SHAPES[9:15]
        assert names == [n for n, _ in expected]


def test_bow_sums_one_embedding_per_channel_and_value_into_e_channels():
    model = ACModel(ModelConfig(**SIZES, cell_embedding="bow", cell_embedding_dim=6))
    assert model.image_conv[0].in_channels == 6
    images = make_obs(5)[0]
    with torch.no_grad():
        ref = model.image_conv(embedded(model, images, lambda parts: sum(parts))).flatten(1)
        torch.testing.assert_close(model.encode_image(images), ref)
    # The names are those of the concat model: only how the three lookups combine changes.
    assert [n for n, _ in shapes(model)][:3] == ["type_embedding.weight", "color_embedding.weight", "state_embedding.weight"]


@pytest.mark.parametrize("norm", ["none", "batch", "layer"])
def test_endpool_keeps_the_7x7_map_and_max_pools_it_once_at_the_end(norm):
    model = ACModel(ModelConfig(**SIZES, conv_stem="endpool", conv_channels=(12, 10, 9), conv_norm=norm)).eval()
    layers = list(model.image_conv)
    assert not any(isinstance(layer, nn.MaxPool2d) for layer in layers)  # no lower pool
    convs = [layer for layer in layers if isinstance(layer, nn.Conv2d)]
    assert [(c.kernel_size, c.padding, c.out_channels) for c in convs] == [((3, 3), (1, 1), c) for c in (12, 10, 9)]
    norms = [i for i, layer in enumerate(layers) if isinstance(layer, (nn.BatchNorm2d, nn.GroupNorm))]
    assert norms == ([] if norm == "none" else [1, 4, 7])  # right after each conv, before its ReLU
    assert all(isinstance(layers[i], nn.BatchNorm2d if norm == "batch" else nn.GroupNorm) for i in norms)
    images = make_obs(4)[0]
    with torch.no_grad():
        maps = model.image_conv(embedded(model, images, lambda parts: torch.cat(parts, dim=-1)))
        assert maps.shape == (4, 9, 7, 7)
        torch.testing.assert_close(model.encode_image(images), maps.amax(dim=(2, 3)))
    # The image width is the last conv's: the heads read it beside the mission and direction.
    assert model.actor[0].in_features == 9 + model.cfg.text_hidden + model.cfg.direction_embedding_dim


def test_batch_norm_state_is_float32_arrays_that_travel_with_the_weights():
    torch.manual_seed(0)
    src, dst = ACModel(ModelConfig(**SMALL)), ACModel(ModelConfig(**SMALL))
    assert not any("num_batches_tracked" in name for name in src.state_dict())
    assert any(name.endswith("running_var") for name in src.state_dict())
    images, directions, tokens = make_obs(8)
    for _ in range(3):  # train mode: the running statistics move off their start
        src(images, directions, tokens)
    assert all(src.state_dict()[n].abs().sum() > 0 for n in src.state_dict() if n.endswith("running_mean"))
    load_arrays(dst, parameters_to_arrays(src))
    dst.load_state_dict(src.state_dict())  # strict: the checkpoint format holds the same names
    src.eval()
    dst.eval()
    with torch.no_grad():
        torch.testing.assert_close(src(images, directions, tokens)[0].logits, dst(images, directions, tokens)[0].logits)


@pytest.mark.parametrize("norm", ["none", "batch", "layer"])
def test_a_residual_block_with_zeroed_convs_and_film_passes_its_input_through(norm):
    torch.manual_seed(0)
    block = FiLMBlock(text_hidden=5, channels=4, norm=norm, residual=True)
    plain = FiLMBlock(text_hidden=5, channels=4, norm=norm, residual=False)
    x, text = torch.rand(3, 4, 7, 7), torch.randn(3, 5)
    for b in (block, plain):
        with torch.no_grad():
            for conv in (b.conv1, b.conv2):
                conv.weight.zero_()
                conv.bias.zero_()
            assert not b.film.weight.any() and not b.film.bias.any()  # FiLM starts zeroed
        for mode in (True, False):
            b.train(mode)
            with torch.no_grad():
                out = b(x, text)
            torch.testing.assert_close(out, x if b.residual else torch.zeros_like(x))


def test_a_layer_normed_block_is_one_function_per_observation_and_ignores_its_convs_scale():
    # Without a norm the residual blocks' activations grew without bound in training (to 10^4, the
    # memory's gates saturated: results/student-gradients/); with "layer" a block's output does not
    # depend on how large its first conv's outputs are, nor, unlike batch norm, on the rest of the batch.
    torch.manual_seed(0)
    block = FiLMBlock(text_hidden=5, channels=4, norm="layer", residual=False).train()
    x, text = torch.rand(6, 4, 7, 7), torch.randn(6, 5)
    with torch.no_grad():
        torch.nn.init.normal_(block.film.weight)
        out = block(x, text)
        torch.testing.assert_close(block(x[:2], text[:2]), out[:2])  # the batch does not matter
        block.eval()
        torch.testing.assert_close(block(x, text), out)  # nor the mode: acting is training's function
        block.conv1.weight.mul_(100.0)  # its norm comes right after it (conv2's is after FiLM's shift)
        block.conv1.bias.mul_(100.0)
        torch.testing.assert_close(block(x, text), out, rtol=1e-4, atol=1e-4)
    assert isinstance(block.norm1, nn.GroupNorm) and block.norm1.num_groups == 1


def test_memory_skip_lets_the_heads_read_the_view_past_a_memory_that_does_not_vary():
    # A memory whose output is the same for every observation (as measured in results/student-gradients/)
    # leaves the heads blind; with memory_skip they read the LSTM's input beside its output.
    images, directions, tokens = make_obs(6)
    logits = {}
    for skip in (False, True):
        torch.manual_seed(0)
        model = ACModel(ModelConfig(**SIZES, use_memory=True, memory_size=8, memory_skip=skip)).eval()
        joint = model.memory_rnn.input_size
        assert model.actor[0].in_features == model.critic[0].in_features == 8 + (joint if skip else 0)
        with torch.no_grad():
            for p in model.memory_rnn.parameters():
                p.zero_()  # h = o * tanh(c) with every gate at sigmoid(0): the same for any input
            dist, _, memory = model(images, directions, tokens, model.initial_memory(6))
        assert memory.shape == (6, 16)  # the memory carried between steps is the LSTM's, skip or not
        logits[skip] = dist.logits
    assert torch.allclose(logits[False], logits[False][:1].expand(6, -1))  # blind
    assert not torch.allclose(logits[True], logits[True][:1].expand(6, -1), atol=1e-4)


def test_film_blocks_condition_the_view_on_the_mission_and_learn():
    torch.manual_seed(0)
    model = ACModel(ModelConfig(**SMALL)).eval()
    assert len(model.film_blocks) == 2 and all(b.residual for b in model.film_blocks)
    images, directions, tokens = make_obs(6)
    same_view = images[:1].expand(6, -1, -1, -1)  # one view, six missions
    with torch.no_grad():
        text = model.encode_text(tokens)
        start = model.encode_image(same_view, text)
        torch.testing.assert_close(start[0], start[1])  # zeroed FiLM: the blocks start unconditioned
        for block in model.film_blocks:
            block.film.weight.normal_(0, 0.5)
        views = model.encode_image(same_view, text)
    assert not torch.allclose(views[0], views[1])
    model.train()
    dist, value, _ = model(images, directions, tokens)
    (dist.log_prob(torch.zeros(6)).sum() + value.sum()).backward()
    assert all(block.film.weight.grad.abs().sum() > 0 for block in model.film_blocks)


def test_film_on_an_endpool_stem_conditions_its_convs_after_the_first():
    model = ACModel(ModelConfig(**SIZES, conv_stem="endpool", conv_channels=(8, 6, 5), film=True)).eval()
    assert [layer.out_features for layer in model.film] == [12, 10]  # (scale, shift) for conv 2 and conv 3
    images, _, tokens = make_obs(4)
    same_view = images[:1].expand(4, -1, -1, -1)
    with torch.no_grad():
        for layer in model.film:
            layer.weight.normal_(0, 0.5)
        views = model.encode_image(same_view, model.encode_text(tokens))
    assert not torch.allclose(views[0], views[1])


@pytest.mark.parametrize("use_memory", [False, True])
def test_the_babyai_model_runs_forward_and_backward(use_memory):
    torch.manual_seed(0)
    model = ACModel(ModelConfig(**SIZES, **BABYAI, use_memory=use_memory))
    assert model.image_conv[0].in_channels == 128 and len(model.film_blocks) == 2
    images, directions, tokens = make_obs(6)
    memory = model.initial_memory(6) if use_memory else None
    dist, value, memory = model(images, directions, tokens, memory)
    assert dist.logits.shape == (6, 5) and value.shape == (6,)
    assert (memory is None) == (not use_memory)
    (dist.log_prob(torch.zeros(6)).sum() + value.sum()).backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name


@pytest.mark.parametrize("options", [SMALL, {**SMALL, "conv_norm": "none", "film_residual": False},
                                     {**SIZES, "cell_embedding": "bow", "film": True, "film_blocks": 1}],
                         ids=["babyai", "no-norm-no-residual", "lowpool-bow-film-block"])
def test_new_models_round_trip_over_the_wire_arrays(options):
    torch.manual_seed(0)
    src = ACModel(ModelConfig(**{**SIZES, **options}))
    torch.manual_seed(1)
    dst = ACModel(ModelConfig(**{**SIZES, **options}))
    for block in src.film_blocks:  # FiLM starts zeroed in both: make it count
        nn.init.normal_(block.film.weight)
    arrays = parameters_to_arrays(src)
    assert list(arrays) == list(src.state_dict()) and all(a.dtype == np.float32 for a in arrays.values())
    wire = {k: np.frombuffer(v.tobytes(), dtype=np.float32).reshape(v.shape) for k, v in arrays.items()}
    load_arrays(dst, wire)
    src.eval()
    dst.eval()
    obs = make_obs(5)
    with torch.no_grad():
        assert torch.equal(src(*obs)[0].logits, dst(*obs)[0].logits)


@pytest.mark.parametrize("options, message", [
    ({"cell_embedding": "sum"}, "ModelConfig.cell_embedding must be one of concat, bow"),
    ({"conv_stem": "pool"}, "ModelConfig.conv_stem must be one of lowpool, endpool"),
    ({"conv_norm": "group"}, "ModelConfig.conv_norm must be one of none, batch, layer"),
    ({"film_blocks": -1}, "ModelConfig.film_blocks must be an integer >= 0"),
    ({"film_blocks": True}, "ModelConfig.film_blocks must be an integer >= 0"),
    ({"film_blocks": 2, "film_residual": "yes"}, "ModelConfig.film_residual must be true or false"),
    ({"film_residual": False}, "ModelConfig.film_residual = false needs film_blocks >= 1"),
    ({"memory_skip": True}, "ModelConfig.memory_skip = true needs use_memory = true"),
    ({"use_memory": True, "memory_skip": 1}, "ModelConfig.memory_skip must be true or false"),
    ({"conv_stem": "endpool", "conv_channels": ()}, "ModelConfig.conv_channels must be a tuple of integers >= 1"),
    ({"conv_stem": "endpool", "conv_channels": (8, 0)}, "ModelConfig.conv_channels must be a tuple of integers >= 1"),
    ({"conv_stem": "endpool", "conv_channels": [8, 8]}, "ModelConfig.conv_channels must be a tuple"),
    ({"conv_channels": (16, 32)}, "ModelConfig.conv_channels must be three integers >= 1 with conv_stem = lowpool"),
    ({"conv_stem": "endpool", "conv_channels": (8,), "film": True}, "ModelConfig.film conditions the stem's convs"),
])
def test_bad_options_are_refused_naming_the_field(options, message):
    with pytest.raises(ValueError, match=message):
        ModelConfig(**SIZES, **options)


def test_config_tables_check_the_options_too():
    with pytest.raises(ConfigError, match="model.conv_stem must be one of lowpool, endpool"):
        build(ModelConfig, {"conv_stem": "babyai"}, "model")
    cfg = build(ModelConfig, {"conv_stem": "endpool", "conv_channels": [32, 32], "film_blocks": 2}, "model")
    assert cfg.conv_channels == (32, 32) and cfg.film_blocks == 2
