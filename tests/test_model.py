"""ACModel shapes, PAD invariance, determinism, and the weights wire format."""

import dataclasses

import numpy as np
import pytest
import torch

from common.rl.model import ACModel, ModelConfig, load_arrays, parameters_to_arrays

# Explicit sizes so these tests do not depend on the tokenizer/encoding modules.
SIZES = dict(vocab_size=40, n_types=20, n_colors=8, n_states=3)


def make_obs(batch: int, length: int = 10, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    images = torch.stack([torch.randint(0, SIZES["n_types"], (batch, 7, 7), generator=g),
                          torch.randint(0, SIZES["n_colors"], (batch, 7, 7), generator=g),
                          torch.randint(0, SIZES["n_states"], (batch, 7, 7), generator=g)],
                         dim=-1).to(torch.uint8)
    directions = torch.randint(0, 4, (batch,), generator=g).to(torch.uint8)
    tokens = torch.zeros(batch, length, dtype=torch.uint8)
    for b in range(batch):  # missions of varied length, right-padded with PAD=0
        n = 1 + b % (length - 2)
        tokens[b, :n] = torch.randint(1, SIZES["vocab_size"], (n,), generator=g).to(torch.uint8)
    return images, directions, tokens


@pytest.mark.parametrize("use_memory,film", [(False, False), (True, False), (False, True), (True, True)])
def test_output_shapes(use_memory, film):
    torch.manual_seed(0)
    model = ACModel(ModelConfig(**SIZES, use_memory=use_memory, film=film))
    images, directions, tokens = make_obs(6)
    dist, value, memory = model(images, directions, tokens, model.initial_memory(6))
    assert dist.logits.shape == (6, 5)
    assert dist.sample().shape == (6,)
    assert value.shape == (6,)
    if use_memory:
        assert memory.shape == (6, 2 * model.cfg.memory_size)
        assert not torch.equal(memory, model.initial_memory(6))
    else:
        assert memory is None


def test_trailing_pad_does_not_change_output():
    torch.manual_seed(0)
    model = ACModel(ModelConfig(**SIZES))
    images, directions, tokens = make_obs(5, length=8)
    padded = torch.cat([tokens, torch.zeros(5, 7, dtype=torch.uint8)], dim=1)
    with torch.no_grad():
        d1, v1, _ = model(images, directions, tokens)
        d2, v2, _ = model(images, directions, padded)
    torch.testing.assert_close(d1.logits, d2.logits)
    torch.testing.assert_close(v1, v2)
    # Same row alone (a different batch max length) gives the same answer too.
    with torch.no_grad():
        d3, v3, _ = model(images[:1], directions[:1], tokens[:1])
    torch.testing.assert_close(d3.logits[0], d1.logits[0])


def test_repeated_missions_match_rows_alone():
    # encode_text runs the GRU once per distinct mission; each row must still get its own.
    torch.manual_seed(0)
    model = ACModel(ModelConfig(**SIZES))
    images, directions, tokens = make_obs(6)
    tokens = tokens[[0, 1, 0, 2, 1, 0]]
    with torch.no_grad():
        batch = model(images, directions, tokens)[0].logits
        alone = torch.cat([model(images[i:i + 1], directions[i:i + 1], tokens[i:i + 1])[0].logits
                           for i in range(6)])
    torch.testing.assert_close(batch, alone)


def test_tokens_and_image_matter():
    # Guards the PAD test against a model that ignores its text input altogether.
    torch.manual_seed(0)
    model = ACModel(ModelConfig(**SIZES))
    images, directions, tokens = make_obs(4)
    other = tokens.clone()
    other[:, 0] = tokens[:, 0] % (SIZES["vocab_size"] - 1) + 1  # a different real token id
    with torch.no_grad():
        base = model(images, directions, tokens)[0].logits
        text = model(images, directions, other)[0].logits
        view = model(torch.zeros_like(images), directions, tokens)[0].logits
    assert not torch.allclose(base, text)
    assert not torch.allclose(base, view)


def test_empty_mission_is_rejected():
    model = ACModel(ModelConfig(**SIZES))
    images, directions, tokens = make_obs(2)
    tokens[1] = 0
    with pytest.raises(ValueError, match="non-PAD"):
        model(images, directions, tokens)


def test_deterministic():
    torch.manual_seed(1)
    a = ACModel(ModelConfig(**SIZES))
    torch.manual_seed(1)
    b = ACModel(ModelConfig(**SIZES))
    obs = make_obs(4)
    with torch.no_grad():
        da, va, _ = a(*obs)
        da2, va2, _ = a(*obs)
        db, vb, _ = b(*obs)
    assert torch.equal(da.logits, da2.logits) and torch.equal(va, va2)
    assert torch.equal(da.logits, db.logits) and torch.equal(va, vb)


def test_arrays_round_trip():
    torch.manual_seed(0)
    src = ACModel(ModelConfig(**SIZES, use_memory=True))
    torch.manual_seed(1)
    dst = ACModel(ModelConfig(**SIZES, use_memory=True))
    arrays = parameters_to_arrays(src)
    assert list(arrays) == list(src.state_dict())
    assert all(a.dtype == np.float32 for a in arrays.values())
    # Read-only buffers, as decoded from the wire.
    wire = {k: np.frombuffer(v.tobytes(), dtype=np.float32).reshape(v.shape)
            for k, v in arrays.items()}
    load_arrays(dst, wire)
    obs = make_obs(3)
    with torch.no_grad():
        assert torch.equal(src(*obs)[0].logits, dst(*obs)[0].logits)
    # The arrays are copies: training src afterwards does not change them.
    with torch.no_grad():
        next(src.parameters()).add_(1.0)
    assert np.array_equal(arrays[next(iter(arrays))], wire[next(iter(wire))])


@pytest.mark.parametrize("corrupt, message", [
    (lambda a: a.pop("critic.2.bias"), "missing parameter 'critic.2.bias'"),
    (lambda a: a.update(extra=np.zeros(1, np.float32)), "unexpected parameter 'extra'"),
    (lambda a: a.update({"critic.2.bias": np.zeros(2, np.float32)}), "critic.2.bias.*shape"),
    (lambda a: a.update({"critic.2.bias": np.zeros(1, np.float64)}), "critic.2.bias.*float64"),
    (lambda a: a.update({"critic.2.bias": np.full(1, np.nan, np.float32)}), "non-finite"),
])
def test_load_arrays_rejects(corrupt, message):
    model = ACModel(ModelConfig(**SIZES))
    before = parameters_to_arrays(model)
    arrays = parameters_to_arrays(ACModel(ModelConfig(**SIZES)))
    corrupt(arrays)
    with pytest.raises(ValueError, match=message):
        load_arrays(model, arrays)
    after = parameters_to_arrays(model)
    assert all(np.array_equal(before[k], after[k]) for k in before)  # nothing half-loaded


def test_model_config_validation():
    with pytest.raises(ValueError, match="ModelConfig.hidden"):
        ModelConfig(**SIZES, hidden=0)
    with pytest.raises(ValueError, match="ModelConfig.conv_channels"):
        ModelConfig(**SIZES, conv_channels=(16, 32))
    with pytest.raises(dataclasses.FrozenInstanceError):
        ModelConfig(**SIZES).hidden = 3  # type: ignore[misc]
    with pytest.raises(ValueError, match="ModelConfig.film must be true or false"):
        ModelConfig(**SIZES, film="yes")


def test_film_starts_as_the_plain_network_then_encodes_the_view_for_the_mission():
    torch.manual_seed(0)
    plain, film = ACModel(ModelConfig(**SIZES)), ACModel(ModelConfig(**SIZES, film=True))
    missing, unexpected = film.load_state_dict(plain.state_dict(), strict=False)
    assert sorted(missing) == ["film.0.bias", "film.0.weight", "film.1.bias", "film.1.weight"] and not unexpected
    images, directions, tokens = make_obs(6)
    with torch.no_grad():
        torch.testing.assert_close(film(images, directions, tokens)[1], plain(images, directions, tokens)[1])
        text = film.encode_text(tokens)
        for layer in film.film:
            layer.weight.normal_(0, 0.5)
        same_view = images[:1].expand(6, -1, -1, -1)  # one view, six missions
        views = film.encode_image(same_view, text)
    assert not torch.allclose(views[0], views[1])  # the view's encoding depends on the mission
    torch.testing.assert_close(plain.encode_image(same_view)[0], plain.encode_image(same_view)[1])
    # The FiLM layers learn: an A2C-like loss reaches them.
    dist, value, _ = film(images, directions, tokens)
    (dist.log_prob(torch.zeros(6)).sum() + value.sum()).backward()
    assert all(layer.weight.grad.abs().sum() > 0 for layer in film.film)


def test_cell_lookup_matches_three_separate_embeddings_forward_and_backward():
    # encode_image looks the type, colour and state ids up in the three tables stacked; it must
    # equal three nn.Embedding lookups side by side, gradients included.
    import numpy as np

    from tests.test_messages import random_images

    model = ACModel(ModelConfig())
    images = torch.from_numpy(random_images(np.random.default_rng(0), (9, 7, 7)))
    out = model.encode_image(images)
    out.square().sum().backward()
    fused = [e.weight.grad.clone() for e in (model.type_embedding, model.color_embedding, model.state_embedding)]
    model.zero_grad()
    ids = images.long()
    cells = torch.cat([model.type_embedding(ids[..., 0]), model.color_embedding(ids[..., 1]),
                       model.state_embedding(ids[..., 2])], dim=-1)
    ref = model.image_conv(cells.permute(0, 3, 1, 2)).flatten(1)  # the lowpool stem ends on a 1x1 map
    ref.square().sum().backward()
    torch.testing.assert_close(out, ref)
    for got, e in zip(fused, (model.type_embedding, model.color_embedding, model.state_embedding)):
        torch.testing.assert_close(got, e.weight.grad)
    assert "cell_offsets" not in model.state_dict()  # the wire format is unchanged


@pytest.mark.parametrize("greedy", [False, True])
def test_acting_from_the_actor_head_matches_the_full_forward(greedy):
    # Policy reads only the actor head: its actions and log-probabilities must be those of the
    # Categorical that ACModel.forward returns.
    import numpy as np

    from common.agent.policy import Policy
    from tests.test_messages import random_images

    rng = np.random.default_rng(3)
    policy = Policy(ModelConfig(), greedy=greedy, seed=5)
    images = random_images(rng, (12, 7, 7))
    directions = rng.integers(0, 4, 12).astype(np.uint8)
    tokens = np.zeros((12, 8), np.uint8)
    tokens[:, :3] = rng.integers(1, 30, (12, 3))
    actions, logp, _ = policy(images, directions, tokens)
    with torch.no_grad():
        dist, _, _ = policy.model(torch.from_numpy(images), torch.from_numpy(directions), torch.from_numpy(tokens))
    torch.testing.assert_close(torch.from_numpy(logp), dist.log_prob(torch.from_numpy(actions).long()))
    if greedy:
        assert (actions == dist.probs.argmax(1).numpy()).all()


def test_policy_load_reaches_the_model_every_time():
    # Policy.load copies into a state_dict it keeps: each new version must reach the model's own
    # parameters, and the mission cache of the old version must go.
    import numpy as np

    from common.agent.policy import Policy
    from common.wire import messages

    policy = Policy(ModelConfig(), greedy=True)
    images, directions, tokens = (np.zeros((2, 7, 7, 3), np.uint8), np.zeros(2, np.uint8),
                                  np.array([[3, 4, 0], [5, 0, 0]], np.uint8))
    for version, seed in enumerate((1, 2, 1)):
        torch.manual_seed(seed)
        src = ACModel(ModelConfig())
        wire = messages.decode(messages.encode(messages.make_weights(version, 0, parameters_to_arrays(src), sync=True)),
                               messages.Weights)
        policy.load(wire)
        policy(images, directions, tokens)  # fills the mission cache at this version
        with torch.no_grad():
            expected = src.encode_text(torch.from_numpy(tokens))
            assert torch.equal(policy._encode_missions(tokens), expected)
        assert all(torch.equal(a, b) for a, b in zip(policy.model.state_dict().values(), src.state_dict().values()))


def test_a_checkpoint_of_the_lstmcell_memory_loads_into_the_lstm():
    # Before the memory was an nn.LSTM (one layer, whole sequences per call) it was an LSTMCell:
    # the same weights under names without `_l0`, which load_state_dict renames.
    torch.manual_seed(0)
    model = ACModel(ModelConfig(**SIZES, use_memory=True, memory_size=16))
    cell = torch.nn.LSTMCell(model.memory_rnn.input_size, 16)
    old = {k: v for k, v in model.state_dict().items() if not k.startswith("memory_rnn.")}
    old |= {f"memory_rnn.{k}": v for k, v in cell.state_dict().items()}
    model.load_state_dict(old)
    torch.testing.assert_close(model.memory_rnn.weight_hh_l0, cell.weight_hh)
    x, memory = torch.randn(3, model.memory_rnn.input_size), torch.randn(3, 32)
    with torch.no_grad():
        h, c = cell(x, memory.chunk(2, dim=1))
        out, (h2, c2) = model.memory_rnn(x.unsqueeze(0), tuple(m.unsqueeze(0) for m in memory.chunk(2, dim=1)))
    torch.testing.assert_close(out[0], h)
    torch.testing.assert_close(c2[0], c)


def test_one_step_of_the_memory_is_the_lstm_over_a_sequence_of_one():
    # Acting steps the memory through the fused cell; the learner runs nn.LSTM over whole
    # sequences: the same weights must give the same numbers and gradients either way.
    torch.manual_seed(0)
    model = ACModel(ModelConfig(**SIZES, use_memory=True, memory_size=16))
    x, memory = torch.randn(5, model.memory_rnn.input_size, requires_grad=True), torch.randn(5, 32)
    model.encode = lambda *_: x  # features' LSTM input, whatever the view and the mission
    h, after = model.features(None, None, None, memory)
    out, (h2, c2) = model.memory_rnn(x.unsqueeze(0), tuple(m.unsqueeze(0) for m in memory.chunk(2, dim=1)))
    torch.testing.assert_close(h, out[0])
    torch.testing.assert_close(after, torch.cat([h2[0], c2[0]], dim=1))
    grads = torch.autograd.grad(after.square().sum(), [x, model.memory_rnn.weight_hh_l0])
    expected = torch.autograd.grad(torch.cat([h2[0], c2[0]], dim=1).square().sum(), [x, model.memory_rnn.weight_hh_l0])
    for g, e in zip(grads, expected):
        torch.testing.assert_close(g, e)
