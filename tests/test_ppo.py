"""PPO and the learned helpers: learning on a tiny kernel task, LSTM state at episode boundaries,
the opponent window, checkpoint round trips, the frozen opponent model, and the shipped `ours`."""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmark.world.env import SmartHelpEnv
from benchmark.world.episodes import make_episode
from models import train_policy as TP
from models.features import observation_features
from models.networks import empty_window, push_window
from models.policy import HelpPolicy, PolicyConfig, zero_carry
from models.ppo import PPO, PPOConfig
from tests.toy_kitchen import toy_kitchen

TINY = PolicyConfig(core="lstm", hidden=32, slot_width=16, type_embed=8)
TINY_OPP = {"embed": 4, "width": 16, "obj_layers": 1, "obj_heads": 2, "obj_mlp": 16, "agent": 8,
            "state": 16, "time_layers": 1, "time_heads": 2, "time_mlp": 16, "head": 16}  # fmt: skip


@pytest.fixture(scope="module")
def toy_env():
    """The toy kitchen and a pool where the person cannot switch the microwave on (MakeBreakfast:
    KeepOn(Microwave) is necessary, and only the helper can achieve it)."""
    k = toy_kitchen()
    env = SmartHelpEnv([k])
    eps = [make_episode(k, "MakeBreakfast", "toggle_on", seed=s) for s in range(16)]
    return env, env.episode(eps)


@pytest.fixture(scope="module")
def tiny_algo(toy_env):
    """A tiny LSTM PPO on the toy pool, shared so its jitted functions compile once."""
    env, pool = toy_env
    return PPO(env.bank, pool, TINY), PPOConfig(n_envs=4, n_steps=40, minibatches=1, epochs=1)


def test_ppo_learns_a_tiny_kernel_task(toy_env) -> None:
    env, pool = toy_env
    ppo = PPOConfig(n_envs=32, n_steps=16, epochs=2, minibatches=2, lr=3e-3, ent_coef=0.003,
                    lambda_e=1.0)  # fmt: skip
    algo = PPO(env.bank, pool, PolicyConfig(core="mlp", hidden=64, slot_width=32, type_embed=8))
    rs = algo.init(jax.random.key(0), ppo)
    rewards = []
    for _ in range(20):
        rs, m = algo.update(rs, ppo)
        rewards.append(float(m["reward_per_step"]))  # over all rollout steps: unbiased
    first, last = np.mean(rewards[:3]), np.mean(rewards[-3:])
    # The untrained helper switches the microwave on only by chance (about half the episodes end
    # at the step limit: reward per step near 0); the trained one does it at the right moment
    # (+20 and the task done within a few steps, many episodes per rollout).
    assert first < 0.6, rewards
    assert last > 1.5, rewards


def test_lstm_state_resets_at_episode_start() -> None:
    env = SmartHelpEnv([toy_kitchen()])
    ep = env.episode(make_episode(toy_kitchen(), "MakeBreakfast", "open", seed=0))
    obs = jax.tree_util.tree_map(lambda x: x[None], env.reset(jax.random.key(0), ep).obs)
    f = observation_features(obs)
    policy = HelpPolicy(TINY)
    params = policy.init(jax.random.key(1), zero_carry(TINY, 1), f, None, jnp.ones(1, bool))
    junk = (jnp.full((1, 32), 3.0), jnp.full((1, 32), -2.0))
    c_start, logits_start, v_start = policy.apply(params, junk, f, None, jnp.ones(1, bool))
    c_zero, logits_zero, v_zero = policy.apply(
        params, zero_carry(TINY, 1), f, None, jnp.ones(1, bool)
    )
    np.testing.assert_allclose(logits_start, logits_zero, atol=1e-6)
    np.testing.assert_allclose(c_start[1], c_zero[1], atol=1e-6)
    _, logits_cont, _ = policy.apply(params, junk, f, None, jnp.zeros(1, bool))
    assert not np.allclose(logits_cont, logits_zero, atol=1e-4)  # memory is used mid-episode


def test_rollout_rescan_matches_across_episode_boundaries(tiny_algo) -> None:
    """The update's re-scan from the rollout's initial LSTM state, with the stored start flags,
    reproduces the rollout's log-probabilities and values exactly, across episode ends."""
    algo, ppo = tiny_algo  # 40 steps > the 30-step limit: every env restarts inside the rollout
    rs = algo.init(jax.random.key(2), ppo)
    rs, traj, carry0, _ = algo.rollout(rs, ppo)
    assert np.asarray(traj.start[1:]).any(axis=0).all()  # a boundary inside each env's sequence
    np.testing.assert_array_equal(np.asarray(traj.start[1:]), np.asarray(traj.done[:-1]))
    logits, values = jax.jit(algo.sequence_outputs)(rs.params, traj, carry0)
    logp = jnp.take_along_axis(jax.nn.log_softmax(logits), traj.action[..., None], -1)[..., 0]
    np.testing.assert_allclose(logp, traj.logp, atol=1e-4)
    np.testing.assert_allclose(values, traj.value, atol=1e-4)


def test_window_push_and_clear() -> None:
    env = SmartHelpEnv([toy_kitchen()])
    ep = env.episode(make_episode(toy_kitchen(), "MakeCoffee", "height", seed=0))
    s = env.reset(jax.random.key(0), ep)
    obs = jax.tree_util.tree_map(lambda x: x[None], s.obs)
    window, valid = empty_window(obs)
    assert window.step.shape == (1, 5) and not valid.any()
    for t in range(7):
        o = obs.replace(step=jnp.asarray([t], jnp.int32))
        window, valid = push_window(window, valid, o, jnp.asarray([t == 0]))
    np.testing.assert_array_equal(window.step[0], [2, 3, 4, 5, 6])  # oldest first
    assert valid.all()
    window, valid = push_window(window, valid, obs, jnp.asarray([True]))  # a new episode
    np.testing.assert_array_equal(valid[0], [False] * 4 + [True])
    assert (window.parent_slot[0, :4] == -1).all() and (window.main.held_slot[0, :4] == -1).all()


def test_policy_checkpoint_round_trip(tmp_path, tiny_algo) -> None:
    algo, ppo = tiny_algo
    rs, *_ = algo.rollout(algo.init(jax.random.key(3), ppo), ppo)  # compiled by the test above
    noise = lambda x: x + 0.1 * jax.random.normal(jax.random.key(5), x.shape)  # noqa: E731
    rs = rs.replace(params=jax.tree_util.tree_map(noise, rs.params))
    cfg = {"name": "t", "policy": {"core": "lstm", "hidden": 32, "slot_width": 16,
                                   "type_embed": 8}, "opponent": None}  # fmt: skip
    path = TP.save_policy(tmp_path / "p.msgpack", cfg, rs.params, {"note": 1})
    cfg2, params2, meta = TP.read_policy(path)
    assert cfg2 == cfg and meta == {"note": 1}
    for a, b in zip(
        jax.tree_util.tree_leaves(rs.params), jax.tree_util.tree_leaves(params2), strict=True
    ):
        np.testing.assert_allclose(a, b, rtol=2e-3, atol=1e-4)  # stored as float16
    # The resumable state is exact (float32, optimizer and RNG included).
    TP.save_state(tmp_path / "s.msgpack", rs, {"phase": 0, "update": 1})
    fresh = algo.init(jax.random.key(9), ppo)
    back, prog = TP.load_state(tmp_path / "s.msgpack", fresh)
    assert prog == {"phase": 0, "update": 1}
    same = jax.tree_util.tree_map(lambda a, b: bool(jnp.all(a == b)), rs.opt_state, back.opt_state)
    assert all(jax.tree_util.tree_leaves(same))
    exact = jax.tree_util.tree_map(lambda a, b: bool(jnp.all(a == b)), rs.params, back.params)
    assert all(jax.tree_util.tree_leaves(exact))
    assert jnp.all(jax.random.key_data(back.key) == jax.random.key_data(rs.key))
    (tmp_path / "bad.msgpack").write_bytes(b"not msgpack")
    with pytest.raises(TP.ConfigError, match="corrupt|unreadable"):
        TP.read_policy(tmp_path / "bad.msgpack")


@pytest.fixture(scope="module")
def tiny_opponent():
    return TP.make_opponent({"init": {"seed": 0, "config": TINY_OPP}})


def test_opponent_features_carry_no_gradient(toy_env, tiny_opponent) -> None:
    from models.networks import opponent_features

    env, pool = toy_env
    spec, opp_params = tiny_opponent
    s = env.reset(jax.random.key(0), jax.tree_util.tree_map(lambda x: x[0], pool))
    w, v = empty_window(jax.tree_util.tree_map(lambda x: x[None], s.obs))
    v = v.at[:, -1].set(True)
    g = jax.jit(jax.grad(lambda p: jnp.sum(spec.apply(p, w, v).goal_feature)))(opp_params)
    g_stop = jax.jit(jax.grad(lambda p: jnp.sum(opponent_features(spec, p, w, v))))(opp_params)
    assert any(float(jnp.abs(x).sum()) > 0 for x in jax.tree_util.tree_leaves(g))
    assert all(float(jnp.abs(x).sum()) == 0 for x in jax.tree_util.tree_leaves(g_stop))


@pytest.mark.slow
def test_opponent_model_stays_frozen(toy_env, tiny_opponent) -> None:
    """PPO updates with the opponent model in the loop change the policy, never the opponent."""
    env, pool = toy_env
    spec, opp_params = tiny_opponent
    before = jax.tree_util.tree_map(np.array, opp_params)
    ppo = PPOConfig(n_envs=2, n_steps=3, minibatches=1, epochs=1, lr=1e-2)
    algo = PPO(env.bank, pool, TINY, spec, opp_params)
    rs = algo.init(jax.random.key(4), ppo)
    p0 = jax.tree_util.tree_map(np.array, rs.params)
    for _ in range(2):
        rs, m = algo.update(rs, ppo)
    assert np.isfinite(float(m["policy_loss"]))
    moved = jax.tree_util.tree_map(lambda a, b: not np.allclose(a, b), p0, rs.params)
    assert any(jax.tree_util.tree_leaves(moved))  # the policy learned
    same = jax.tree_util.tree_map(lambda a, b: np.array_equal(a, b), before, algo.opponent_params)
    assert all(jax.tree_util.tree_leaves(same))  # the opponent model did not
    # Only the policy's parameters are optimised.
    n_policy = len(jax.tree_util.tree_leaves(rs.params))
    n_opp = len(jax.tree_util.tree_leaves(opp_params))
    n_adam = len(jax.tree_util.tree_leaves(rs.opt_state[1].inner_state[0].mu))
    assert n_adam == n_policy and n_opp > 0


def test_config_errors(tmp_path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"name": "x", "policy": {}, "ppo": {}, "phases": [{}],
                               "kitchens": "18-21"}))  # fmt: skip
    with pytest.raises(TP.ConfigError, match="test kitchens"):
        TP.load_config(bad)
    bad.write_text(
        json.dumps({"name": "x", "policy": {}, "ppo": {"lr": 1}, "phases": [{"lrr": 1}]})
    )
    with pytest.raises(TP.ConfigError, match="unknown PPO settings"):
        TP.load_config(bad)
    with pytest.raises(TP.ConfigError, match="not found"):
        TP.load_config(tmp_path / "missing.json")
    ok = {"name": "x", "policy": {}, "ppo": {}, "phases": [{}]}
    bad.write_text(json.dumps({**ok, "protocol": "v9"}))
    with pytest.raises(TP.ConfigError, match="unknown protocol 'v9'"):
        TP.load_config(bad)
    bad.write_text(json.dumps({**ok, "protocol": "v1", "step_limits": "x.json"}))
    with pytest.raises(TP.ConfigError, match="fixed step limit"):
        TP.load_config(bad)
    for path in sorted(TP.CONFIG_DIR.glob("*.json")):  # every shipped config is valid
        cfg = TP.load_config(path)
        assert cfg["name"] == path.stem and max(cfg["kitchens"]) < 20


def test_ours_runs_with_the_shipped_checkpoint(tmp_path) -> None:
    from benchmark.app.runner import EpisodeRunner
    from benchmark.manifest import load_manifest

    entries = load_manifest()["episodes"][:1]
    runner = EpisodeRunner("ours", kitchens=[e["kitchen"] for e in entries])
    for e in entries:
        rec = runner.run(e)
        assert rec["error"] is None, rec["error"]
        assert 1 <= rec["length"] <= 30 and len(rec["helper_actions"]) == rec["length"]
        # Its beliefs are the frozen opponent model's: a goal distribution and a capability.
        beliefs = rec["beliefs"]
        assert beliefs["predictor"] == "om"
        probs = [p for _, p in beliefs["goal_distribution"]]
        assert probs and all(0 <= p <= 1 for p in probs) and sum(probs) <= 1 + 1e-6
        cap = beliefs["capability"]
        assert len(cap["vector"]) == 6 and abs(sum(cap["type_probs"]) - 1) < 1e-5


def _v2_config(tmp_path, limits: list[int], **over) -> Path:
    """A tiny protocol-v2 End2end config on kitchen 0 with a hand-made step-limits file."""
    from benchmark.kitchens import load_kitchen
    from models.ppo import pool_episodes
    from models.step_limits import pool_digest

    digest = pool_digest(pool_episodes([load_kitchen(0)], len(limits), 0, protocol=2))
    rec = {"protocol": "v2", "size": len(limits), "seed": 0, "kitchens": [0], "max_steps": limits,
           "pool_digest": digest}  # fmt: skip
    (tmp_path / "limits.json").write_text(json.dumps({**rec, **over}))
    cfg = {"name": "tiny_v2", "kitchens": "0", "pool_size": len(limits), "protocol": "v2",
           "step_limits": "limits.json",
           "policy": {"core": "mlp", "hidden": 16, "slot_width": 8, "type_embed": 4},
           "ppo": {"n_envs": 2, "n_steps": 4, "epochs": 1, "minibatches": 1},
           "phases": [{"name": "p1", "lambda_e": 1.0, "updates": 1}]}  # fmt: skip
    path = tmp_path / "tiny_v2.json"
    path.write_text(json.dumps(cfg))
    return path


def test_v2_training_uses_the_protocol_and_the_step_limits(tmp_path) -> None:
    """A v2 config trains under the v2 person and observation, on pool episodes that carry the
    limits file's step limits; a limits file made for another pool is refused."""
    limits = [5, 9, 12, 30]
    path = _v2_config(tmp_path, limits)
    cfg = TP.load_config(path)
    env, pool = TP.training_pool(cfg)
    assert env.config.person == "v2" and env.config.main_dropout > 0
    assert np.asarray(pool.max_steps).tolist() == limits
    assert bool(np.all(np.asarray(pool.maintain)))  # the v2 goal rules
    # Episodes end at their own limit: the first (limit 5) with a helper that waits.
    s = env.reset(jax.random.key(0), jax.tree_util.tree_map(lambda x: x[0], pool))
    for _ in range(5):
        assert not bool(s.truncated)
        s = env.step(s, jnp.int32(0))
    assert bool(s.truncated or s.terminated) and int(s.world.step) <= 5
    ckpt = TP.train(path, tmp_path / "out", progress=False, log=lambda _m: None, seed=3)
    config, _, meta = TP.read_policy(ckpt)
    assert config["protocol"] == "v2" and config["seed"] == 3 and config["pool_seed"] == 0
    assert meta["updates"] == 1
    # init_checkpoint: a second run starts from that checkpoint's parameters (fine-tuning).
    ft = json.loads(path.read_text())
    ft.update(name="tiny_v2_ft", init_checkpoint=str(ckpt), phases=[{"name": "p", "lr": 0.0}])
    (tmp_path / "tiny_v2_ft.json").write_text(json.dumps(ft))
    ckpt2 = TP.train(tmp_path / "tiny_v2_ft.json", tmp_path / "out", progress=False,
                     log=lambda _m: None)  # fmt: skip
    _, p1, _ = TP.read_policy(ckpt)
    _, p2, meta2 = TP.read_policy(ckpt2)
    assert meta2["init_from"] == str(ckpt)
    same = jax.tree_util.tree_map(lambda a, b: np.allclose(a, b, atol=1e-3), p1, p2)
    assert all(jax.tree_util.tree_leaves(same))  # lr 0: the parameters it started from
    with pytest.raises(TP.ConfigError, match="made for the pool"):
        TP.training_pool(TP.load_config(_v2_config(tmp_path, limits, seed=1)))
    with pytest.raises(TP.ConfigError, match="made for the pool"):
        TP.training_pool(TP.load_config(_v2_config(tmp_path, limits, size=5)))
    with pytest.raises(TP.ConfigError, match="pool digest differs"):
        TP.training_pool(TP.load_config(_v2_config(tmp_path, limits, pool_digest="0")))


def test_the_shipped_v2_configs_read_limits_made_for_their_pool() -> None:
    """Every shipped v2 config's step-limits file matches its pool (sizes, seed, kitchens and the
    episodes' digest), and its limits are the oracle's length + the slack, at most 30."""
    from benchmark import config as C

    cfgs = [TP.load_config(p) for p in sorted(TP.CONFIG_DIR.glob("*.json"))]
    v2 = [c for c in cfgs if c["protocol"] == "v2"]
    pools = {(c["step_limits"], c["pool_size"], c["pool_seed"], tuple(c["kitchens"])) for c in v2}
    assert len(v2) == 7 and len(pools) == 1  # the seven variants train on one pool
    for cfg in v2[:1]:
        _, pool = TP.training_pool(cfg)  # raises on a mismatched file
        path = Path(cfg["_path"])
        rec = json.loads((path.parent / cfg["step_limits"]).read_text())
        want = [min(30, n + C.V2_SLACK) if ok else 30
                for n, ok in zip(rec["oracle_length"], rec["oracle_finished"], strict=True)]  # fmt: skip
        assert np.asarray(pool.max_steps).tolist() == want == rec["max_steps"]


@pytest.mark.slow
def test_oracle_limits_are_the_oracles_lengths_plus_the_slack() -> None:
    """`models.step_limits.oracle_limits` (worker processes) gives, per pool episode, the length of
    `oracle_necessary` played in this process + the slack."""
    from agents import make_agent
    from benchmark import config as C
    from benchmark.episode import play_episode
    from benchmark.world.protocol import get_protocol
    from models.ppo import pool_episodes
    from models.step_limits import oracle_limits

    rec = oracle_limits([0, 1], size=3, seed=5, workers=1, progress=False)
    proto = get_protocol("v2")
    env = SmartHelpEnv([0, 1], proto.env_config())
    agent = make_agent("oracle_necessary")
    for i, ep in enumerate(pool_episodes(env.kitchens, 3, 5, proto.rules)):
        played = play_episode(env, agent, ep, i)
        n, ok = int(played.state.world.step), bool(played.state.terminated)
        assert (rec["oracle_length"][i], rec["oracle_finished"][i]) == (n, ok)
        assert rec["max_steps"][i] == (min(30, n + C.V2_SLACK) if ok else 30)
