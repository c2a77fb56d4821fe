"""PPO's clipped losses, minibatches and update, checked against numbers worked out by hand, and PPO
through the Trainer, the config and a real `tscl up`."""

import copy
import csv
import json
import math

import numpy as np
import pytest
import torch
from torch.distributions import Categorical

from common.rl.a2c import A2CConfig, evaluate, gae
from common.rl.model import ModelConfig
from common.rl.ppo import PPOConfig, make_optimizer, minibatches, ppo_loss, update
from tests.test_a2c import SIZES, make_model, make_rollout, t

pytestmark = pytest.mark.timeout(60)

EPS = 0.2
# (ratio, advantage) -> min(r A, clip(r, 0.8, 1.2) A), by hand:
CASES = [
    (1.1, 1.0, 1.1),   # inside the range: r A
    (1.5, 1.0, 1.2),   # above, A > 0: clipped to 1.2 A (pessimistic side)
    (0.5, 1.0, 0.5),   # below, A > 0: r A = 0.5 is the smaller
    (0.5, -1.0, -0.8),  # below, A < 0: clipped to 0.8 A (pessimistic side)
    (1.5, -1.0, -1.5),  # above, A < 0: r A = -1.5 is the smaller
    (0.9, -2.0, -1.8),  # inside: r A
]
CLIPPED = [False, True, False, True, False, False]  # where the clipped term is the one taken


def surrogate_inputs(logits=None):
    """A Categorical over 3 actions, action 0 taken with p = 0.5, and old log-probs giving CASES' ratios."""
    n = len(CASES)
    logits = torch.log(t([[0.5, 0.25, 0.25]] * n)) if logits is None else logits
    dist = Categorical(logits=logits)
    actions = torch.zeros(n, dtype=torch.long)
    old_logp = math.log(0.5) - torch.log(t([r for r, _, _ in CASES]))
    advantages = t([a for _, a, _ in CASES])
    return dist, actions, old_logp, advantages


def test_clipped_surrogate_hand_computed():
    dist, actions, old_logp, advantages = surrogate_inputs()
    zeros = torch.zeros(len(CASES))
    cfg = PPOConfig(clip_eps=EPS, entropy_coef=0.0)
    loss, stats = ppo_loss(dist, zeros, actions, old_logp, zeros, advantages, zeros, cfg)
    expected = -sum(m for _, _, m in CASES) / len(CASES)  # -(1.1 + 1.2 + 0.5 - 0.8 - 1.5 - 1.8) / 6
    assert stats["losses/policy"] == pytest.approx(expected, rel=1e-6)
    assert stats["losses/value"] == 0.0
    assert loss.item() == pytest.approx(expected, rel=1e-6)
    assert stats["losses/total"] == pytest.approx(expected, rel=1e-6)
    assert stats["charts/clip_frac"] == pytest.approx(4 / 6)  # 1.5, 0.5, 0.5 and 1.5 are outside [0.8, 1.2]
    kl = sum(r - 1 - math.log(r) for r, _, _ in CASES) / len(CASES)
    assert stats["charts/approx_kl"] == pytest.approx(kl, rel=1e-5)
    entropy = -(0.5 * math.log(0.5) + 0.5 * math.log(0.25))
    assert stats["losses/entropy"] == pytest.approx(-entropy, rel=1e-6)


def test_no_policy_gradient_where_the_ratio_is_clipped():
    logits = torch.log(t([[0.5, 0.25, 0.25]] * len(CASES))).requires_grad_()
    dist, actions, old_logp, advantages = surrogate_inputs(logits)
    zeros = torch.zeros(len(CASES))
    cfg = PPOConfig(clip_eps=EPS, entropy_coef=0.0, value_coef=0.0)
    loss, _ = ppo_loss(dist, zeros, actions, old_logp, zeros, advantages, zeros, cfg)
    loss.backward()
    for row, clipped in zip(logits.grad, CLIPPED):
        assert (row.abs().max().item() == 0.0) == clipped, (row, clipped)


@pytest.mark.parametrize("clip_value", [True, False])
def test_value_clipping(clip_value):
    # old V = 0, return 1, eps 0.2. V = 0.5: (0.5-1)^2 = 0.25, clipped V 0.2: 0.64, the larger taken
    # (and no gradient through the clamp); V = -0.5: 2.25 against 1.44; V = 0.1 is inside: 0.81.
    values = t([0.5, -0.5, 0.1]).requires_grad_()
    dist = Categorical(logits=torch.zeros(3, 5))
    actions = torch.zeros(3, dtype=torch.long)
    logp = dist.log_prob(actions)
    cfg = PPOConfig(clip_eps=EPS, value_coef=1.0, entropy_coef=0.0, clip_value=clip_value)
    loss, stats = ppo_loss(dist, values, actions, logp, torch.zeros(3), torch.zeros(3), torch.ones(3), cfg)
    loss.backward()
    if clip_value:
        assert stats["losses/value"] == pytest.approx((0.64 + 2.25 + 0.81) / 3, rel=1e-6)
        torch.testing.assert_close(values.grad, t([0.0, -3.0, -1.8]) / 3)
    else:
        assert stats["losses/value"] == pytest.approx((0.25 + 2.25 + 0.81) / 3, rel=1e-6)
        torch.testing.assert_close(values.grad, t([-1.0, -3.0, -1.8]) / 3)


@pytest.mark.parametrize("kwargs, field, allowed", [
    (dict(lr=0.0), "lr", "> 0"), (dict(adam_eps=-1.0), "adam_eps", "> 0"),
    (dict(gamma=1.5), "gamma", r"in \[0, 1\]"), (dict(gae_lambda=-0.1), "gae_lambda", r"in \[0, 1\]"),
    (dict(entropy_coef=-1.0), "entropy_coef", ">= 0"), (dict(value_coef=float("nan")), "value_coef", ">= 0"),
    (dict(max_grad_norm=0.0), "max_grad_norm", "> 0"), (dict(clip_eps=0.0), "clip_eps", "> 0"),
    (dict(epochs=0), "epochs", "an integer >= 1"), (dict(epochs=2.5), "epochs", "an integer >= 1"),
    (dict(minibatch_size=0), "minibatch_size", "an integer >= 1"),
    (dict(frames_per_env=0), "frames_per_env", "an integer >= 1"),
    (dict(recurrence=0), "recurrence", "an integer >= 1"),
    (dict(recurrence=3), "recurrence", r"a divisor of frames_per_env \(128\)"),
    (dict(recurrence=4, minibatch_size=6), "minibatch_size", r"a multiple of recurrence \(4\)"),
])
def test_config_validation(kwargs, field, allowed):
    with pytest.raises(ValueError, match=rf"PPOConfig\.{field} must be {allowed}, got"):
        PPOConfig(**kwargs)


def test_config_defaults_are_torch_acs_ppo():
    cfg = PPOConfig()
    assert (cfg.lr, cfg.adam_eps, cfg.gamma, cfg.gae_lambda, cfg.entropy_coef, cfg.value_coef, cfg.max_grad_norm,
            cfg.clip_eps, cfg.epochs, cfg.minibatch_size, cfg.frames_per_env, cfg.recurrence, cfg.clip_value,
            cfg.normalize_advantages) == (1e-3, 1e-8, 0.99, 0.95, 0.01, 0.5, 0.5, 0.2, 4, 256, 128, 1, True, False)
    assert isinstance(make_optimizer([torch.nn.Parameter(torch.zeros(1))], cfg), torch.optim.Adam)


def test_minibatches_partition():
    batches = minibatches(23, 5, torch.Generator().manual_seed(0))
    assert [len(b) for b in batches] == [5, 5, 5, 5, 3]
    assert sorted(torch.cat(batches).tolist()) == list(range(23))
    assert torch.cat(batches).tolist() != list(range(23))  # shuffled


@pytest.mark.parametrize("use_memory, recurrence, minibatch_size, per_epoch", [
    (False, 1, 6, 4),  # 20 single steps in minibatches of 6, 6, 6, 2
    (True, 5, 10, 2),  # 4 chunks of 5 steps, two per minibatch
])
def test_each_epoch_trains_on_every_sample_once(monkeypatch, use_memory, recurrence, minibatch_size, per_epoch):
    # The old log-probs are all different, so each minibatch's say which samples it holds.
    import common.rl.ppo as ppo

    seen = []

    def spy(dist, values, actions, old_logp, *rest):
        seen.append(old_logp.detach().clone())
        return real(dist, values, actions, old_logp, *rest)

    real = ppo.ppo_loss
    monkeypatch.setattr(ppo, "ppo_loss", spy)
    rollout = make_rollout(T=5, B=4)
    rollout.logp = (-1.0 - 0.01 * np.arange(20).reshape(5, 4)).astype(np.float32)
    model = make_model(use_memory=use_memory, memory_size=16)
    cfg = PPOConfig(epochs=3, frames_per_env=5, recurrence=recurrence, minibatch_size=minibatch_size)
    update(model, make_optimizer(model.parameters(), cfg), rollout, cfg)
    assert len(seen) == 3 * per_epoch
    for epoch in range(3):
        batch = seen[epoch * per_epoch:(epoch + 1) * per_epoch]
        np.testing.assert_array_equal(np.sort(torch.cat([b.flatten() for b in batch]).numpy()),
                                      np.sort(rollout.logp.flatten()))
        assert all(b.shape[0] == recurrence for b in batch)  # [recurrence, chunks]
        if recurrence > 1:
            for chunk in torch.cat(batch, dim=1).T:  # consecutive steps of one env
                assert any(np.array_equal(chunk.numpy(), rollout.logp[:, env]) for env in range(4))



@pytest.mark.parametrize("use_memory, memory_skip", [(False, False), (True, False), (True, True)])
def test_the_first_epoch_starts_at_ratio_one_on_on_policy_data(monkeypatch, use_memory, memory_skip):
    # Old log-probs that the model itself gives (as a worker's, on-policy): the first minibatch,
    # before any step, has pi / pi_old = 1 everywhere; the second epoch, after one, does not.
    import common.rl.ppo as ppo

    ratios = []

    def spy(dist, values, actions, old_logp, *rest):
        ratios.append(torch.exp(dist.log_prob(actions) - old_logp).detach())
        return real(dist, values, actions, old_logp, *rest)

    real = ppo.ppo_loss
    monkeypatch.setattr(ppo, "ppo_loss", spy)
    model = make_model(use_memory=use_memory, memory_skip=memory_skip, memory_size=16)
    rollout = memory_rollout() if use_memory else make_rollout(T=5, B=4)
    rollout.actions = np.random.default_rng(1).integers(0, 5, (5, 4)).astype(np.uint8)
    with torch.no_grad():
        dist, _, _, _ = evaluate(model, rollout)
        rollout.logp = dist.log_prob(torch.from_numpy(rollout.actions).long()).numpy().astype(np.float32)
    cfg = PPOConfig(frames_per_env=5, recurrence=5 if use_memory else 1, minibatch_size=20, epochs=2)
    stats = update(model, make_optimizer(model.parameters(), cfg), rollout, cfg)
    assert len(ratios) == 2  # one minibatch of all 20 samples per epoch
    torch.testing.assert_close(ratios[0], torch.ones_like(ratios[0]), rtol=0, atol=1e-5)
    assert not torch.allclose(ratios[1], torch.ones_like(ratios[1]), rtol=0, atol=1e-5)
    assert stats["charts/clip_frac"] < 1

def memory_rollout(seed=0):
    rollout = make_rollout(T=5, B=4, reward=1.0, seed=seed)  # env 0 ends an episode after step 2
    rollout.memory = np.random.default_rng(seed).normal(size=(1, 4, 32)).astype(np.float32)
    return rollout


def test_one_chunk_per_env_is_the_full_sequence_computation():
    # recurrence = T: each chunk is an env's whole rollout, from the worker's memory, so the one
    # minibatch must give the loss and the gradient (SGD: params - lr * grad) of a pass over the
    # whole sequence with back-propagation through time.
    cfg = PPOConfig(frames_per_env=5, recurrence=5, minibatch_size=20, epochs=1, max_grad_norm=1e6)
    rollout = memory_rollout()
    model = make_model(use_memory=True, memory_size=16)
    ref = copy.deepcopy(model)
    stats = update(model, torch.optim.SGD(model.parameters(), lr=0.5), rollout, cfg)

    dist, values, last_value, _ = evaluate(ref, rollout)
    rewards, dones = torch.from_numpy(rollout.rewards), torch.from_numpy(rollout.dones)
    adv, ret = gae(rewards, values.detach(), dones, last_value, cfg.gamma, cfg.gae_lambda)
    loss, ref_stats = ppo_loss(dist, values, torch.from_numpy(rollout.actions).long(), torch.from_numpy(rollout.logp),
                               values.detach(), adv, ret, cfg)
    loss.backward()
    torch.optim.SGD(ref.parameters(), lr=0.5).step()
    for key in ("losses/total", "losses/policy", "losses/value", "losses/entropy"):
        assert stats[key] == pytest.approx(ref_stats[key], rel=1e-5, abs=1e-7), key
    for p, q in zip(model.parameters(), ref.parameters()):
        torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-6)

    # Single steps (no BPTT) give the same loss but not the same gradient: the test tells them apart.
    one_step = PPOConfig(frames_per_env=5, recurrence=1, minibatch_size=20, epochs=1, max_grad_norm=1e6)
    shadow = make_model(use_memory=True, memory_size=16)
    update(shadow, torch.optim.SGD(shadow.parameters(), lr=0.5), rollout, one_step)
    assert not all(torch.allclose(p, q, rtol=1e-4, atol=1e-6) for p, q in zip(shadow.parameters(), model.parameters()))


@pytest.mark.parametrize("use_memory", [False, True])
def test_update_raises_the_advantaged_action(use_memory):
    model = make_model(use_memory=use_memory, memory_size=16)
    cfg = PPOConfig(frames_per_env=5, minibatch_size=10 if use_memory else 8, recurrence=5 if use_memory else 1)
    rollout = make_rollout(reward=5.0)  # action 3 everywhere, rewarded against a near-zero critic
    obs = tuple(torch.from_numpy(a[0]) for a in (rollout.images, rollout.directions, rollout.tokens))
    with torch.no_grad():
        before = model(*obs)[0].probs[:, 3].mean().item()
    stats = update(model, make_optimizer(model.parameters(), cfg), rollout, cfg)
    with torch.no_grad():
        after = model(*obs)[0].probs[:, 3].mean().item()
    assert after > before + 1e-3
    assert set(stats) == {"losses/policy", "losses/value", "losses/entropy", "losses/total", "charts/clip_frac",
                          "charts/approx_kl", "charts/grad_norm", "charts/entropy", "charts/value_mean"}
    assert all(math.isfinite(v) for v in stats.values())
    assert 0 <= stats["charts/clip_frac"] <= 1 and stats["charts/approx_kl"] >= 0


@pytest.mark.parametrize("conv_norm", ["none", "batch"])
def test_a_non_finite_gradient_leaves_the_weights_and_the_optimizer_as_they_were(monkeypatch, conv_norm):
    import common.rl.ppo as ppo

    model = make_model(conv_norm=conv_norm)
    cfg = PPOConfig(frames_per_env=5, minibatch_size=2, epochs=1)
    opt = make_optimizer(model.parameters(), cfg)
    update(model, opt, make_rollout(seed=1), cfg)  # the optimizer has moments to lose
    params, state = [p.detach().clone() for p in model.parameters()], copy.deepcopy(opt.state_dict())
    buffers = [b.clone() for b in model.buffers()]  # with "batch", batch norm's running statistics
    steps = []
    real_step = opt.step
    opt.step = lambda: (steps.append(1), real_step())
    rollout = make_rollout(seed=2)
    rollout.rewards[4, 1] = np.nan  # env 1's advantages are NaN, the other envs' are not
    # Sample c is env c % 4's: env 1's last, so that minibatches step before one fails.
    order = torch.tensor(sorted(range(20), key=lambda c: c % 4 == 1))
    monkeypatch.setattr(ppo, "minibatches", lambda n, size: list(order.split(size)))
    with pytest.raises(RuntimeError, match="non-finite"):
        update(model, opt, rollout, cfg)
    assert len(steps) == 7  # seven minibatches of finite samples stepped; the eighth holds env 1's first
    assert all(torch.equal(a, b) for a, b in zip(params, model.parameters()))
    assert all(torch.equal(a, b) for a, b in zip(buffers, model.buffers()))
    after = opt.state_dict()
    for key, moments in state["state"].items():
        for name, value in moments.items():
            assert torch.equal(value, after["state"][key][name]), name


def test_trainer_trains_checkpoints_and_refuses_the_other_algos_checkpoint(tmp_path):
    from common.agent.training import Trainer, check_resume

    model_cfg, ppo_cfg = ModelConfig(**SIZES), PPOConfig(frames_per_env=5, minibatch_size=10, epochs=1)
    trainer = Trainer(model_cfg, ppo_cfg, seed=1, algo="ppo")
    assert isinstance(trainer.optimizer, torch.optim.Adam) and trainer.weights("sync").frames_per_env == 5
    stats = trainer.train([make_rollout(B=2, seed=0), make_rollout(B=2, seed=1)], vtrace=False)
    assert "charts/clip_frac" in stats and (trainer.version, trainer.frames) == (1, 20)
    with pytest.raises(ValueError, match="V-trace is A2C's"):
        trainer.train([make_rollout()], vtrace=True)
    ppo_dir, a2c_dir = tmp_path / "ppo", tmp_path / "a2c"
    path = trainer.save(ppo_dir)

    resumed = Trainer(model_cfg, ppo_cfg, algo="ppo")
    resumed.load(path)
    assert (resumed.version, resumed.frames, resumed.updates) == (1, 20, 1)
    assert all(torch.equal(p, q) for p, q in zip(resumed.model.parameters(), trainer.model.parameters()))
    assert resumed.optimizer.state_dict()["state"][0]["step"] == trainer.optimizer.state_dict()["state"][0]["step"]
    resumed.train([make_rollout(B=4, seed=2)], vtrace=False)

    a2c_path = Trainer(model_cfg, A2CConfig()).save(a2c_dir)
    with pytest.raises(ValueError, match=r"written by a learner with algo = 'a2c', and \[learner\] algo is 'ppo'"):
        Trainer(model_cfg, algo="ppo").load(a2c_path)
    with pytest.raises(ValueError, match=r"written by a learner with algo = 'ppo', and \[learner\] algo is 'a2c'"):
        Trainer(model_cfg).load(path)
    with pytest.raises(ValueError, match="algo = 'ppo'"):
        check_resume(ppo_dir, model_cfg, "a2c")
    check_resume(ppo_dir, model_cfg, "ppo")

    # A checkpoint from before the algorithm was recorded is an A2C learner's.
    from common.runtime.checkpoint import load_torch, save_torch

    state = load_torch(a2c_path)
    del state["algo"]
    save_torch(a2c_path, state)
    Trainer(model_cfg).load(a2c_path)
    with pytest.raises(ValueError, match="algo = 'a2c'"):
        Trainer(model_cfg, algo="ppo").load(a2c_path)
    with pytest.raises(ValueError, match="algo must be one of a2c, ppo"):
        Trainer(model_cfg, algo="dqn")


def test_resuming_a_ppo_run_as_a2c_is_refused_before_anything_starts(tmp_path):
    from typer.testing import CliRunner

    from cli import app
    from common.agent.training import Trainer

    path = Trainer(ModelConfig(), algo="ppo").save(tmp_path)
    result = CliRunner().invoke(app, ["up", "--run-dir", str(tmp_path), "--resume", "--frames", "1000"])
    assert result.exit_code == 2, result.output
    assert "algo = 'ppo', and [learner] algo is 'a2c'" in result.output
    assert not (tmp_path / "logs").exists() and path.exists()


def test_the_config_file_selects_ppo_and_its_table(tmp_path):
    from common.runtime.config import ConfigError
    from services import settings
    from services.up import check_tables

    path = tmp_path / "c.toml"
    path.write_text('[learner]\nalgo = "ppo"\n\n[ppo]\nepochs = 2\nframes_per_env = 64\n')
    learner = settings.configs(path, ("learner",))["learner"]
    assert learner.algo == "ppo" and learner.ppo == PPOConfig(epochs=2, frames_per_env=64)
    assert learner.a2c == A2CConfig()
    check_tables(settings.load_toml(path))  # `tscl up` passes both on to its learner
    settings.check_config(path)
    assert settings.configs(None, ("learner",))["learner"].algo == "a2c"
    path.write_text('[learner]\nalgo = "dqn"\n')
    with pytest.raises(ConfigError, match="learner.algo must be one of a2c, ppo or module:NAME, got 'dqn'"):
        settings.configs(path, ("learner",))
    path.write_text('[learner]\nalgo = "ppo"\n\n[ppo]\nrecurrence = 3\n')
    with pytest.raises(ConfigError, match=r"PPOConfig.recurrence must be a divisor of frames_per_env \(128\)"):
        settings.configs(path, ("learner",))
    # The other algorithm's table would go unused: refused, naming both.
    path.write_text('[ppo]\nepochs = 2\n')
    with pytest.raises(ConfigError, match=r"\[ppo\] sets PPO's settings, and \[learner\] algo is 'a2c'"):
        settings.configs(path, ("learner",))
    path.write_text('[learner]\nalgo = "ppo"\n\n[a2c]\nlr = 0.01\n')
    with pytest.raises(ConfigError, match=r"\[a2c\] sets A2C's settings, and \[learner\] algo is 'ppo'"):
        settings.configs(path, ("learner",))


@pytest.mark.integration
@pytest.mark.timeout(150)
def test_up_trains_with_ppo(procs, endpoint, tmp_path):
    from tests.test_distributed import metrics

    config = tmp_path / "ppo.toml"
    config.write_text('[learner]\nalgo = "ppo"\n\n[ppo]\nframes_per_env = 32\nminibatch_size = 128\n')
    run_dir = tmp_path / "up"
    up = procs.start("up", "--listen", endpoint, "--run", "p", "--run-dir", str(run_dir), "--workers", "1",
                     "--envs-per-worker", "16", "--frames", "8192", "--config", str(config), "--no-progress", name="up")
    assert up.wait(120) == 0, procs.log(up)
    rows = metrics(run_dir)
    assert rows[-1]["frames"] >= 8192
    # Every update trains on one rollout of 16 envs x the [ppo] table's 32 steps, which the worker
    # learnt from the weights message.
    assert [r["frames"] for r in rows] == [512 * (i + 1) for i in range(len(rows))]
    assert all(0 <= r["charts/clip_frac"] <= 1 and math.isfinite(r["charts/approx_kl"]) for r in rows)
    assert not any("charts/rho_mean" in r for r in rows)
    with open(run_dir / "learner_metrics.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert [float(r["charts/approx_kl"]) for r in table] == [r["charts/approx_kl"] for r in rows]
    learner = json.loads((run_dir / "config.json").read_text())["learner"]
    assert learner["algo"] == "ppo" and learner["ppo"]["frames_per_env"] == 32
    assert "learner up (ppo, sync mode)" in (run_dir / "logs" / "learner.log").read_text()


def test_chunks_from_the_workers_memory_train_as_the_replayed_ones_with_the_same_weights():
    # On a rollout the model itself made, the worker's memory at each chunk start is the one the
    # replay reaches: both chunk_memory settings make the same update. A different memory at the
    # second chunk's start makes another one under "worker" only.
    from tests.test_a2c import collected_with_chunk_memory

    rollout, policy = collected_with_chunk_memory(stride=5, steps=10)

    def trained(chunk_memory, memory):
        model = copy.deepcopy(policy.model).train()
        rollout.memory = memory
        cfg = PPOConfig(frames_per_env=10, recurrence=5, minibatch_size=40, epochs=1, chunk_memory=chunk_memory)
        stats = update(model, torch.optim.SGD(model.parameters(), lr=0.5), rollout, cfg)
        return model, stats

    acted = rollout.memory.copy()
    worker, worker_stats = trained("worker", acted)
    replay, replay_stats = trained("replay", acted[:1])  # the first step's memory is all replay reads
    assert worker_stats == pytest.approx(replay_stats, rel=1e-4, abs=1e-6)
    for p, q in zip(worker.parameters(), replay.parameters()):
        torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-6)
    other = acted.copy()
    other[1] += 1.0
    moved, _ = trained("worker", other)
    assert not all(torch.allclose(p, q, rtol=1e-4, atol=1e-6) for p, q in zip(moved.parameters(), worker.parameters()))


def test_reward_scale_multiplies_the_rewards_of_ppos_targets():
    scaled, plain = make_model(use_memory=True, memory_size=16), make_model(use_memory=True, memory_size=16)
    cfg = dict(frames_per_env=5, recurrence=5, minibatch_size=20, epochs=2)
    rollout = memory_rollout()
    times_20 = copy.deepcopy(rollout)
    times_20.rewards = rollout.rewards * 20
    a = update(scaled, make_optimizer(scaled.parameters(), PPOConfig(**cfg)), rollout, PPOConfig(**cfg, reward_scale=20.0))
    b = update(plain, make_optimizer(plain.parameters(), PPOConfig(**cfg)), times_20, PPOConfig(**cfg))
    assert a == pytest.approx(b, rel=1e-5)
    assert (rollout.rewards == 1.0).all()


@pytest.mark.parametrize("field, value, match", [
    ("chunk_memory", "learner", "chunk_memory must be one of 'replay', 'worker'"),
    ("reward_scale", 0.0, "reward_scale must be > 0"),
    ("lr_schedule", "cosine", "lr_schedule must be one of 'constant', 'linear'"),
    ("lr_end", 1.0, r"lr_end must be in \[0, lr"),
    ("entropy_schedule", "exp", "entropy_schedule must be one of"),
    ("entropy_coef_end", -0.1, "entropy_coef_end must be >= 0"),
])
def test_bad_training_options_are_named(field, value, match):
    with pytest.raises(ValueError, match=f"PPOConfig.{match}"):
        PPOConfig(**{field: value})
