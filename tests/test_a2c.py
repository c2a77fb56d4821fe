"""GAE, V-trace, the A2C loss and update, checked against numbers worked out by hand."""

import math

import numpy as np
import pytest
import torch

from common.rl.a2c import A2CConfig, a2c_loss, concat_rollouts, gae, make_optimizer, update, vtrace
from common.rl.model import ACModel, ModelConfig
from common.rl.rollout import Rollout

SIZES = dict(vocab_size=40, n_types=20, n_colors=8, n_states=3)


def t(rows):
    return torch.tensor(rows, dtype=torch.float32)


# Two envs over T=3 steps, as [T, B]: env 0 ends an episode after step 1, env 1 after step 2.
REWARDS = t([[1, 0], [0, 1], [2, 0]])
VALUES = t([[0.5, 1], [1, 2], [0, 1]])
DONES = torch.tensor([[False, False], [True, False], [False, True]])
LAST_VALUE = t([4, 10])


def test_gae_hand_computed():
    adv, ret = gae(REWARDS, VALUES, DONES, LAST_VALUE, gamma=0.5, lam=0.5)
    # env 0: delta_2 = 2 + .5*4 - 0 = 4;  delta_1 = 0 - 1 = -1 (done: no bootstrap);
    #        delta_0 = 1 + .5*1 - .5 = 1;  A_0 = 1 + .25 * A_1 = 0.75
    # env 1: delta_2 = 0 - 1 = -1 (done: last_value 10 ignored); delta_1 = 1 + .5*1 - 2 = -0.5,
    #        A_1 = -0.5 + .25*(-1) = -0.75; delta_0 = 0 + .5*2 - 1 = 0, A_0 = .25*(-0.75)
    torch.testing.assert_close(adv, t([[0.75, -0.1875], [-1, -0.75], [4, -1]]))
    torch.testing.assert_close(ret, t([[1.25, 0.8125], [0, 1.25], [4, 0]]))


def nstep_returns(rewards, dones, last_value, gamma):
    """Reference: R_t = sum_k gamma^(k-t) r_k up to the episode end or T, + gamma^n V(s_T)."""
    T, B = rewards.shape
    out = torch.zeros(T, B)
    for b in range(B):
        for s in range(T):
            total, discount = 0.0, 1.0
            for k in range(s, T):
                total += discount * rewards[k, b].item()
                discount *= gamma
                if dones[k, b]:
                    break
            else:
                total += discount * last_value[b].item()
            out[s, b] = total
    return out


def random_batch(T=6, B=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    rewards = torch.rand(T, B, generator=g)
    values = torch.randn(T, B, generator=g)
    dones = torch.rand(T, B, generator=g) < 0.3
    last_value = torch.randn(B, generator=g)
    return rewards, values, dones, last_value


def test_gae_lambda_one_is_nstep():
    rewards, values, dones, last_value = random_batch()
    adv, ret = gae(rewards, values, dones, last_value, gamma=0.9, lam=1.0)
    expected = nstep_returns(rewards, dones, last_value, 0.9)
    torch.testing.assert_close(ret, expected)
    torch.testing.assert_close(adv, expected - values)


def test_gae_lambda_zero_is_one_step_td():
    rewards, values, dones, last_value = random_batch()
    adv, _ = gae(rewards, values, dones, last_value, gamma=0.9, lam=0.0)
    next_values = torch.cat([values[1:], last_value[None]])
    torch.testing.assert_close(adv, rewards + 0.9 * (~dones) * next_values - values)


def test_vtrace_hand_computed_with_clipping():
    rewards = t([[1, 0], [0, 1], [2, 0]])
    values = t([[1, 1], [2, 2], [0, 1]])
    dones = torch.tensor([[False, False], [False, True], [False, False]])
    last_value = t([4, 2])
    # env 0 is off-policy, pi/mu = 2, 0.5, 1.5; env 1 on-policy.
    behaviour = torch.log(t([[0.25, 0.3], [0.5, 0.3], [0.2, 0.3]]))
    target = torch.log(t([[0.5, 0.3], [0.25, 0.3], [0.3, 0.3]]))
    vs, pg = vtrace(behaviour, target, rewards, values, dones, last_value,
                    gamma=0.5, rho_bar=1.2, c_bar=1.0)
    # env 0: rho = 1.2, 0.5, 1.2 (clipped at 1.2); c = 1, 0.5, 1 (clipped at 1)
    #   deltas: 1.2*(1 + .5*2 - 1) = 1.2;  0.5*(0 + .5*0 - 2) = -1;  1.2*(2 + .5*4 - 0) = 4.8
    #   v_2 = 0 + 4.8 = 4.8;  v_1 = 2 - 1 + .5*.5*(4.8 - 0) = 2.2;  v_0 = 1 + 1.2 + .5*1*(2.2 - 2) = 2.3
    #   pg: 1.2*(1 + .5*2.2 - 1) = 1.32;  0.5*(0 + .5*4.8 - 2) = 0.2;  1.2*(2 + .5*4 - 0) = 4.8
    # env 1: deltas 0 + .5*2 - 1 = 0;  1 - 2 = -1 (done);  0 + .5*2 - 1 = 0
    #   v_2 = 1;  v_1 = 2 - 1 = 1 (trace cut by the done);  v_0 = 1 + 0 + .5*(1 - 2) = 0.5
    #   pg: 0 + .5*1 - 1 = -0.5;  1 - 2 = -1;  0 + .5*2 - 1 = 0
    torch.testing.assert_close(vs, t([[2.3, 0.5], [2.2, 1], [4.8, 1]]))
    torch.testing.assert_close(pg, t([[1.32, -0.5], [0.2, -1], [4.8, 0]]))


def test_vtrace_on_policy_is_nstep():
    rewards, values, dones, last_value = random_batch(seed=3)
    logp = torch.log(torch.rand(rewards.shape, generator=torch.Generator().manual_seed(4)))
    vs, pg = vtrace(logp, logp, rewards, values, dones, last_value,
                    gamma=0.9, rho_bar=1.0, c_bar=1.0)
    adv, ret = gae(rewards, values, dones, last_value, gamma=0.9, lam=1.0)
    torch.testing.assert_close(vs, ret)
    torch.testing.assert_close(pg, adv)
    torch.testing.assert_close(vs, nstep_returns(rewards, dones, last_value, 0.9))


def test_vtrace_on_policy_targets_are_the_gae_returns_of_its_lambda():
    # The config's gae_lambda holds in every mode: pipelined and async train on the same
    # targets as sync when the policy has not moved.
    rewards, values, dones, last_value = random_batch(seed=5)
    logp = torch.log(torch.rand(rewards.shape, generator=torch.Generator().manual_seed(6)))
    vs, pg = vtrace(logp, logp, rewards, values, dones, last_value, gamma=0.9, rho_bar=1.0, c_bar=1.0, lam=0.8)
    adv, ret = gae(rewards, values, dones, last_value, gamma=0.9, lam=0.8)
    torch.testing.assert_close(vs, ret)
    next_vs = torch.cat([vs[1:], last_value[None]])
    torch.testing.assert_close(pg, rewards + 0.9 * (~dones) * next_vs - values)  # IMPALA's, not GAE's advantage
    assert not torch.allclose(vs, gae(rewards, values, dones, last_value, gamma=0.9, lam=1.0)[1])


def make_model(seed=0, **kw):
    torch.manual_seed(seed)
    return ACModel(ModelConfig(**SIZES, **kw))


def fixed_obs(batch):
    images = torch.zeros(batch, 7, 7, 3, dtype=torch.uint8)
    images[..., 0] = 1
    directions = torch.zeros(batch, dtype=torch.uint8)
    tokens = torch.tensor([[3, 7, 9, 0, 0]] * batch, dtype=torch.uint8)
    return images, directions, tokens


@pytest.mark.parametrize("optimizer", ["rmsprop", "adam"])
def test_loss_gradient_raises_advantaged_action(optimizer):
    model = make_model()
    cfg = A2CConfig(optimizer=optimizer)
    opt = make_optimizer(model.parameters(), cfg)
    obs = fixed_obs(8)
    k = 3
    with torch.no_grad():
        before = model(*obs)[0].probs[0, k].item()
    dist, values, _ = model(*obs)
    actions = torch.full((8,), k)
    loss, stats = a2c_loss(dist, values, actions, torch.ones(8), values.detach(), cfg)
    assert stats["losses/value"] == 0.0
    opt.zero_grad()
    loss.backward()
    opt.step()
    with torch.no_grad():
        after = model(*obs)[0].probs[0, k].item()
    assert after > before + 1e-3


def test_loss_terms():
    logits = torch.log(t([[0.5, 0.25, 0.25]]))
    dist = torch.distributions.Categorical(logits=logits)
    cfg = A2CConfig(entropy_coef=0.1, value_coef=0.5)
    loss, stats = a2c_loss(dist, t([1.0]), torch.tensor([0]), t([2.0]), t([3.0]), cfg)
    entropy = -(0.5 * math.log(0.5) + 0.5 * math.log(0.25))
    assert stats["losses/policy"] == pytest.approx(-2 * math.log(0.5))
    assert stats["losses/value"] == pytest.approx(4.0)
    assert stats["losses/entropy"] == pytest.approx(-entropy)
    assert loss.item() == pytest.approx(-2 * math.log(0.5) + 0.5 * 4.0 - 0.1 * entropy, rel=1e-6)
    assert stats["losses/total"] == pytest.approx(loss.item())


def make_rollout(T=5, B=4, action=3, reward=1.0, seed=0):
    rng = np.random.default_rng(seed)
    images = np.stack([rng.integers(0, 20, (T, B, 7, 7)), rng.integers(0, 8, (T, B, 7, 7)),
                       rng.integers(0, 3, (T, B, 7, 7))], axis=-1).astype(np.uint8)
    tokens = np.zeros((T, B, 6), np.uint8)
    tokens[..., :3] = rng.integers(1, 40, (1, B, 3))
    dones = np.zeros((T, B), bool)
    dones[2, 0] = True
    return Rollout(images=images, directions=rng.integers(0, 4, (T, B)).astype(np.uint8),
                   tokens=tokens, actions=np.full((T, B), action, np.uint8),
                   rewards=np.full((T, B), reward, np.float32), dones=dones,
                   logp=np.full((T, B), math.log(0.2), np.float32),
                   last_images=images[-1].copy(), last_directions=np.zeros(B, np.uint8),
                   last_tokens=tokens[-1].copy())


@pytest.mark.parametrize("use_vtrace", [False, True])
@pytest.mark.parametrize("use_memory", [False, True])
def test_update_rewards_raise_taken_action(use_vtrace, use_memory):
    model = make_model(use_memory=use_memory)
    cfg = A2CConfig()
    opt = make_optimizer(model.parameters(), cfg)
    rollout = make_rollout(reward=5.0)
    obs = tuple(torch.from_numpy(a[0]) for a in (rollout.images, rollout.directions,
                                                  rollout.tokens))
    with torch.no_grad():
        before = model(*obs)[0].probs[:, 3].mean().item()
    stats = update(model, opt, rollout, cfg, vtrace=use_vtrace)
    with torch.no_grad():
        after = model(*obs)[0].probs[:, 3].mean().item()
    assert after > before
    expected = {"losses/policy", "losses/value", "losses/entropy", "losses/total",
                "charts/grad_norm", "charts/entropy", "charts/value_mean"}
    if use_vtrace:
        expected |= {"charts/rho_mean", "charts/rho_clipped_frac"}
    assert set(stats) == expected
    assert all(math.isfinite(v) for v in stats.values())
    assert stats["charts/entropy"] == pytest.approx(math.log(5), abs=0.05)  # starts near uniform


@pytest.mark.parametrize("use_vtrace", [False, True])
def test_update_trains_on_the_configs_lambda(use_vtrace):
    # The value loss is measured against the targets before the step: lambda changes them in
    # every mode (V-trace's traces too), on the same model and rollout.
    def value_loss(lam):
        model, cfg = make_model(), A2CConfig(gae_lambda=lam)
        return update(model, make_optimizer(model.parameters(), cfg), make_rollout(), cfg, vtrace=use_vtrace)["losses/value"]

    assert value_loss(1.0) != pytest.approx(value_loss(0.5), rel=1e-3)
    assert value_loss(0.5) == pytest.approx(value_loss(0.5), rel=1e-6)


def test_update_vtrace_rho_stats():
    model = make_model()
    cfg = A2CConfig()
    rollout = make_rollout()
    rollout.logp[:] = math.log(1e-3)  # behaviour far less likely than the current policy
    stats = update(model, make_optimizer(model.parameters(), cfg), rollout, cfg, vtrace=True)
    assert stats["charts/rho_clipped_frac"] == 1.0
    assert stats["charts/rho_mean"] > 100


@pytest.mark.parametrize("conv_norm", ["none", "batch"])
def test_update_rejects_non_finite_gradient(conv_norm):
    model = make_model(conv_norm=conv_norm)
    cfg = A2CConfig()
    rollout = make_rollout()
    rollout.rewards[0, 0] = np.nan
    before = [p.detach().clone() for p in model.parameters()]
    buffers = [b.clone() for b in model.buffers()]  # with "batch", batch norm's running statistics
    with pytest.raises(RuntimeError):
        update(model, make_optimizer(model.parameters(), cfg), rollout, cfg)
    assert all(torch.equal(a, b) for a, b in zip(before, model.parameters()))
    assert all(torch.equal(a, b) for a, b in zip(buffers, model.buffers()))


def test_memory_is_reset_at_dones():
    # With use_memory, steps after a done must not depend on what came before it.
    model = make_model(use_memory=True)
    a, b = make_rollout(seed=1), make_rollout(seed=1)
    b.images[:3, 0] = 0  # change env 0 before and at its done (step 2) only
    from common.rl.a2c import evaluate
    with torch.no_grad():
        _, va, _, _ = evaluate(model, a)
        _, vb, _, _ = evaluate(model, b)
    torch.testing.assert_close(va[3:, 0], vb[3:, 0])
    assert not torch.allclose(va[:3, 0], vb[:3, 0])


def test_concat_rollouts():
    a, b = make_rollout(B=2, seed=0), make_rollout(B=3, seed=1)
    c = concat_rollouts([a, b])
    assert c.num_steps == 5 and c.num_envs == 5
    assert np.array_equal(c.images[:, 2:], b.images)
    assert np.array_equal(c.last_tokens[:2], a.last_tokens)
    with pytest.raises(ValueError, match="images"):
        concat_rollouts([a, make_rollout(T=4, B=2)])
    with pytest.raises(ValueError):
        concat_rollouts([])


@pytest.mark.parametrize("field, value, allowed", [
    ("lr", 0.0, "> 0"), ("gamma", 1.5, r"in \[0, 1\]"), ("gae_lambda", -0.1, r"in \[0, 1\]"),
    ("entropy_coef", -1.0, ">= 0"), ("value_coef", float("nan"), ">= 0"),
    ("max_grad_norm", 0.0, "> 0"), ("optimizer", "sgd", "'rmsprop', 'adam'"),
    ("rmsprop_alpha", 1.0, r"in \[0, 1\)"), ("rmsprop_eps", 0.0, "> 0"), ("adam_eps", -1.0, "> 0"),
    ("frames_per_env", 0, "integer >= 1"), ("frames_per_env", 2.5, "integer >= 1"),
    ("vtrace_rho_bar", 0.0, "> 0"), ("vtrace_c_bar", -1.0, "> 0"),
])
def test_config_validation(field, value, allowed):
    with pytest.raises(ValueError, match=rf"A2CConfig\.{field} must be .*{allowed}"):
        A2CConfig(**{field: value})


def test_config_defaults_and_optimizers():
    cfg = A2CConfig()
    assert (cfg.lr, cfg.gamma, cfg.gae_lambda, cfg.entropy_coef, cfg.value_coef,
            cfg.max_grad_norm, cfg.rmsprop_alpha, cfg.rmsprop_eps, cfg.frames_per_env) == (
        1e-3, 0.99, 0.95, 0.01, 0.5, 0.5, 0.99, 1e-8, 5)
    params = [torch.nn.Parameter(torch.zeros(1))]
    assert isinstance(make_optimizer(params, cfg), torch.optim.RMSprop)
    assert isinstance(make_optimizer(params, A2CConfig(optimizer="adam")), torch.optim.Adam)


@pytest.mark.parametrize("normalize", [False, True])
def test_advantage_normalisation(monkeypatch, normalize):
    import common.rl.a2c as a2c

    seen = {}
    real = a2c.a2c_loss

    def spy(dist, values, actions, advantages, returns, cfg):
        seen["adv"] = advantages.detach().clone()
        return real(dist, values, actions, advantages, returns, cfg)

    monkeypatch.setattr(a2c, "a2c_loss", spy)
    model = make_model()
    cfg = A2CConfig(normalize_advantages=normalize)
    update(model, make_optimizer(model.parameters(), cfg), make_rollout(reward=5.0), cfg)
    adv = seen["adv"]
    if normalize:
        assert adv.mean().item() == pytest.approx(0, abs=1e-5) and adv.std().item() == pytest.approx(1, abs=1e-4)
    else:
        assert adv.mean().item() > 1  # rewards of 5 against a near-zero critic


DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


@pytest.mark.parametrize("device", DEVICES)
def test_trainer_on_a_device_matches_the_cpu(device):
    """The learner on another device makes the same update (to float tolerance) and still
    publishes CPU arrays; only the CPU runs here unless a GPU is present."""
    from common.agent.training import Trainer

    cfg = ModelConfig(**SIZES)
    ref, other = Trainer(cfg, A2CConfig(), seed=3), Trainer(cfg, A2CConfig(), seed=3, device=device)
    for trainer in (ref, other):
        trainer.train([make_rollout(reward=2.0)], vtrace=True)
    assert next(other.model.parameters()).device.type == device
    for name, array in other.weights("sync").params.items():
        np.testing.assert_allclose(array, ref.weights("sync").params[name], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("use_memory, memory_skip", [(False, False), (True, False), (True, True)])
def test_the_learner_replays_what_the_worker_did(use_memory, memory_skip):
    # The learner's pass over a rollout must give the log-probabilities the worker acted with:
    # with memory, from the state the worker carried into the rollout, and from zero after an
    # episode ended inside it (3-step episodes in 5-step rollouts).
    from common.agent.policy import Policy
    from common.env.household import HouseholdEnv
    from common.rl.a2c import evaluate
    from common.rl.rollout import EnvSlots, collect

    torch.manual_seed(0)
    policy = Policy(ModelConfig(use_memory=use_memory, memory_skip=memory_skip, memory_size=16), seed=1)
    slots = EnvSlots(4, "M1S1", seed=2, make_env=lambda s: HouseholdEnv(subtask=s, max_steps=3))
    memory, ended = policy.initial_memory(4), []

    def replayed(rollout):
        with torch.no_grad():
            dist, _, _, _ = evaluate(policy.model, rollout)
        return dist.log_prob(torch.from_numpy(rollout.actions).long()).numpy()

    for _ in range(3):
        rollout, finished, memory = collect(slots, policy, 5, memory)
        ended += finished
        np.testing.assert_allclose(replayed(rollout), rollout.logp, atol=1e-5)
    assert rollout.dones.any() and ended
    if not use_memory:
        assert rollout.memory is None and memory is None
        return
    assert rollout.memory.shape == (1, 4, 32) and np.abs(rollout.memory).sum() > 0
    # From a zero state instead of the carried one, the steps before each slot's first done differ.
    rollout.memory = np.zeros_like(rollout.memory)
    assert not np.allclose(replayed(rollout), rollout.logp, atol=1e-5)


def test_concat_rollouts_joins_memory():
    a, b = make_rollout(B=2, seed=0), make_rollout(B=3, seed=1)
    assert concat_rollouts([a, b]).memory is None
    a.memory, b.memory = np.ones((2, 2, 4), np.float32), np.zeros((2, 3, 4), np.float32)  # [C, B, K]
    np.testing.assert_array_equal(concat_rollouts([a, b]).memory[1, :, 0], [1, 1, 0, 0, 0])
    b.memory = None
    with pytest.raises(ValueError, match="memory is missing"):
        concat_rollouts([a, b])


def collected_with_chunk_memory(stride=5, steps=10):
    """A rollout a recurrent policy made (3-step episodes), with the memory it acted with at every
    `stride`-th step, after one rollout that leaves it a carried state; and the policy."""
    from common.agent.policy import Policy
    from common.env.household import HouseholdEnv
    from common.rl.rollout import EnvSlots, collect

    torch.manual_seed(0)
    policy = Policy(ModelConfig(use_memory=True, memory_size=16), seed=1)
    slots = EnvSlots(4, "M1S1", seed=2, make_env=lambda s: HouseholdEnv(subtask=s, max_steps=3))
    _, _, memory = collect(slots, policy, 5, policy.initial_memory(4))  # 3-step episodes: no chunk starts one
    rollout, _, _ = collect(slots, policy, steps, memory, stride)
    return rollout, policy


def test_chunks_from_the_workers_memory_replay_what_the_worker_did():
    # The worker's memory at each chunk start is the one the learner's replay reaches with the same
    # weights: both give the worker's log-probabilities, the same values and the same chunk starts.
    from common.rl.a2c import evaluate

    rollout, policy = collected_with_chunk_memory()
    assert rollout.memory.shape == (2, 4, 32) and np.abs(rollout.memory[1]).sum() > 0
    assert rollout.dones[:5].any() and rollout.dones[5:].any()
    actions = torch.from_numpy(rollout.actions).long()
    with torch.no_grad():
        worker = evaluate(policy.model, rollout, 5, from_worker=True)
        replay = evaluate(policy.model, rollout, 5)
        whole = evaluate(policy.model, rollout)  # one chunk of 10 steps
    for dist, values, last_value, starts in (worker, replay, whole):
        np.testing.assert_allclose(dist.log_prob(actions).numpy(), rollout.logp, atol=1e-5)
        torch.testing.assert_close(values, whole[1], rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(last_value, whole[2], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(replay[3], torch.from_numpy(rollout.memory), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(worker[3], torch.from_numpy(rollout.memory))
    assert whole[3].shape == (1, 4, 32)
    # Another memory at the second chunk's start changes that chunk under "worker" only.
    rollout.memory[1] += 1.0
    with torch.no_grad():
        moved = evaluate(policy.model, rollout, 5, from_worker=True)
        still = evaluate(policy.model, rollout, 5)
    assert not torch.allclose(moved[1][5:], whole[1][5:]) and torch.allclose(moved[1][:5], whole[1][:5])
    torch.testing.assert_close(still[1], whole[1])
    with pytest.raises(ValueError, match="memory of 2 chunk starts, its chunks of 2 steps need 5"):
        evaluate(policy.model, rollout, 2, from_worker=True)


@pytest.mark.parametrize("use_vtrace", [False, True])
def test_reward_scale_multiplies_the_learners_rewards_only(use_vtrace):
    # An update with reward_scale 20 is the update on rewards times 20; the rollout's rewards stay the env's.
    scaled, plain = make_model(use_memory=True), make_model(use_memory=True)
    plain.load_state_dict(scaled.state_dict())
    rollout = make_rollout(reward=0.5)
    times_20 = make_rollout(reward=10.0)
    a = update(scaled, make_optimizer(scaled.parameters(), A2CConfig(reward_scale=20.0)), rollout,
               A2CConfig(reward_scale=20.0), vtrace=use_vtrace)
    b = update(plain, make_optimizer(plain.parameters(), A2CConfig()), times_20, A2CConfig(), vtrace=use_vtrace)
    assert a == pytest.approx(b, rel=1e-5)
    for p, q in zip(scaled.parameters(), plain.parameters()):
        torch.testing.assert_close(p, q)
    assert (rollout.rewards == 0.5).all()
