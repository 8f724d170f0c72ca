"""PPO for the helping policy, fully jitted in the PureJaxRL style (SPEC 10; paper section 5.1).

One `update` call = a rollout of `n_steps` steps in `n_envs` vmapped kernel kitchens (`lax.scan`),
GAE, then `epochs` passes of clipped-PPO minibatch steps (optax). Everything inside is one compiled
function of the runner state; the Python loop around it (`models.train_policy`) only logs.

* Episodes: a pool of pre-sampled training episodes (`build_pool`: `sample_training_episode` on the
  training kitchens, stacked `EpisodeArrays` on device). When an episode ends, `pool_step` resets
  that env to a pool episode drawn uniformly at random (the kernel's own `auto_reset` restarts the
  *same* episode, which would train on a fixed set of placements). The step's reward and
  terminated/truncated flags are those of the ending episode; its observation is the new one's.
* Recurrent state: the carry holds the LSTM state and, for models with the opponent model, its
  `models.networks.OpponentMemory`: the 5-frame observation window (oldest first, explicit input,
  never module state) and the frames' cached object features, so that a step runs the object
  transformer on its newest frame only (`cache=False`: on the whole window, as before issue 22).
  `start` flags the first observation of an episode: the policy zeroes its LSTM state there, and
  the memory is cleared before the new frame is pushed. The update re-scans each minibatch's sequences
  from the rollout's initial LSTM state with the same `start` flags, so hidden states match the
  rollout exactly (up to the parameter change).
* Minibatches are sets of whole env sequences ([n_steps, n_envs / minibatches]).
* The opponent model is frozen: its features are computed in the rollout under `stop_gradient`
  with parameters passed in as an argument that no optimizer ever sees, and stored in the
  trajectory (the update never re-runs it).
* Devices (`benchmark.sharding`): the env batch (env states, LSTM carries, opponent windows) is split
  over a one-axis mesh of `devices` devices (default: all), minibatches too; parameters, optimizer
  state, kitchens and the pool are replicated. The update is the single-device function, which XLA
  partitions (GSPMD), gradients all-reduced: the same code on 1..N devices, the same numbers up to
  float summation order (tests/test_sharding.py). `n_envs` and `n_envs / minibatches` must divide
  by the number of devices.
* Rewards are multiplied by `reward_scale` for learning (the logged returns are unscaled).
  Truncation at the step limit is treated as terminal (the step count is an input feature).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from benchmark import config as bconfig
from benchmark import sharding as sh
from benchmark.world import env as kenv
from benchmark.world.bank import KitchenBank
from benchmark.world.episodes import Episode, sample_training_episode
from benchmark.world.pool import pool_seeds
from benchmark.world.state import EpisodeArrays, State
from models.checkpoint import ConfigError
from models.features import Features, observation_features
from models.losses import gae, ppo_loss
from models.networks import (
    OpponentMemory,
    OpponentSpec,
    init_memory,
    opponent_input,
    policy_step,
    step_memory,
)
from models.policy import HelpPolicy, PolicyConfig, zero_carry

_POOL_TAG = 0x9_0_0_1  # mixes into pool episode seeds


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """PPO hyperparameters of one training phase (every field is recorded in the config files)."""

    n_envs: int = 1024
    n_steps: int = 32  # rollout length per update (an episode is <= 30 steps)
    updates: int = 100  # PPO iterations in this phase
    epochs: int = 4
    minibatches: int = 8
    lr: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    reward_scale: float = 0.05  # rewards are O(20); value targets O(1)
    lambda_e: float = 0.0  # weight of the unnecessary-help penalty in this phase

    @classmethod
    def from_dict(cls, d: dict) -> PPOConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown PPO settings {sorted(unknown)}; valid: {sorted(known)}")
        cfg = cls(**d)
        if cfg.n_envs % cfg.minibatches:
            raise ValueError(
                f"n_envs ({cfg.n_envs}) must be divisible by minibatches ({cfg.minibatches})"
            )
        return cfg


# --------------------------------------------------------------------------- episodes


def parse_kitchens(spec: Any) -> list[int]:
    """'0-19' / '0-3,7' / [0, 1] -> sorted ids; test kitchens (20-29) are refused for training."""
    if isinstance(spec, str):
        ids: set[int] = set()
        for part in spec.split(","):
            a, _, b = part.strip().partition("-")
            ids.update(range(int(a), int(b or a) + 1))
    else:
        ids = {int(k) for k in spec}
    bad = sorted(ids & set(range(20, 30)))
    if bad:
        raise ConfigError(f"kitchens {bad} are test kitchens (20-29): never train on them")
    if not ids:
        raise ConfigError("no training kitchens given")
    return sorted(ids)


def pool_episodes(kitchens: Sequence[Any], n: int, seed: int, protocol: int = 1) -> list[Episode]:
    """The `n` training episodes of a pool (episode j: kitchen j mod K) under `protocol`'s rules
    (`Episode.protocol`); the seeds, hence the placements, do not depend on the protocol."""
    seeds = pool_seeds(seed, n, tag=_POOL_TAG)
    return [
        sample_training_episode(kitchens[j % len(kitchens)], int(s), protocol=protocol)
        for j, s in enumerate(seeds)
    ]


def build_pool(env: kenv.SmartHelpEnv, n: int, seed: int, protocol: int = 1) -> EpisodeArrays:
    """`pool_episodes` on the environment's kitchens, stacked (each with the 30-step limit;
    `models.train_policy.training_pool` adds a v2 pool's per-episode limits)."""
    return env.episode(pool_episodes(env.kitchens, n, seed, protocol))


def _take(pool: EpisodeArrays, idx: jax.Array) -> EpisodeArrays:
    return jax.tree_util.tree_map(lambda x: x[idx], pool)


def pool_reset(bank, cfg, pool: EpisodeArrays, key: jax.Array) -> State:
    """Reset one env to a pool episode drawn uniformly."""
    n = pool.row.shape[0]
    return kenv.reset(bank, cfg, key, _take(pool, jax.random.randint(key, (), 0, n)))


def pool_step(bank, cfg, pool: EpisodeArrays, state: State, action, key) -> tuple[State, State]:
    """`env.step`, then, where the episode ended, a fresh pool episode.

    Returns (state to continue from, the stepped state): read this step's reward, terminated,
    truncated and info from the second (the first carries the fresh episode's flags)."""
    nxt = kenv.step(bank, cfg, state, action)
    ended = nxt.terminated | nxt.truncated
    fresh = pool_reset(bank, cfg, pool, key)
    return kenv.keep_where(ended, fresh, nxt), nxt


# --------------------------------------------------------------------------- runner state


@struct.dataclass
class RunnerState:
    params: Any
    opt_state: Any
    env: State
    carry: tuple[jax.Array, jax.Array]
    memory: OpponentMemory | None  # the opponent model's window (and codes); None without one
    start: jax.Array  # bool [B]: env.obs is the first observation of an episode
    ep_return: jax.Array  # float [B] unscaled return of the running episode
    key: jax.Array


@struct.dataclass
class Transition:
    feats: Features
    opp: Any
    start: jax.Array
    action: jax.Array
    logp: jax.Array
    value: jax.Array
    reward: jax.Array
    done: jax.Array
    ep_return: jax.Array  # return of the episode that ended here (valid where done)
    success: jax.Array
    helper_goals: jax.Array
    helper_necessary: jax.Array
    n_necessary: jax.Array


def make_optimizer(ppo: PPOConfig) -> optax.GradientTransformation:
    """Adam with global-norm clipping; the learning rate is a hyperparameter in the optimizer state
    so a later phase can change it and keep the moments."""
    return optax.chain(
        optax.clip_by_global_norm(ppo.max_grad_norm),
        optax.inject_hyperparams(optax.adam)(learning_rate=ppo.lr, eps=1e-5),
    )


def set_lr(opt_state, lr: float):
    """The optimizer state with a new learning rate (for the next phase)."""
    clip, adam = opt_state
    hp = dict(adam.hyperparams)
    hp["learning_rate"] = jnp.asarray(lr, jnp.asarray(hp["learning_rate"]).dtype)
    return (clip, adam._replace(hyperparams=hp))


class PPO:
    """PPO on vmapped kernel kitchens for one policy architecture and opponent spec.

    `init(key, ppo_cfg)` makes parameters, optimizer and envs; `reset_envs` restarts the envs of a
    state (after loading a checkpoint); `update(rs, ppo_cfg)` runs one iteration (jitted per config)
    and returns (new state, metrics dict of scalars). `devices`: how many devices the env batch is
    split over (None: all that `jax.devices()` lists). `env_config`: the protocol's environment
    settings (`benchmark.world.protocol.Protocol.env_config`; default protocol v1's).
    """

    def __init__(
        self,
        bank: KitchenBank,
        pool: EpisodeArrays,
        policy_cfg: PolicyConfig,
        opponent: OpponentSpec | None = None,
        opponent_params: Any = None,
        cache: bool = True,
        devices: int | None = None,
        env_config: bconfig.EnvConfig | None = None,
    ):
        self.mesh = sh.data_mesh(devices)
        # The protocol's person and observation settings (`Protocol.env_config`); λe per phase.
        self.env_config = env_config or bconfig.EnvConfig()
        self.bank, self.pool = sh.replicate((bank, pool), self.mesh)
        self.policy_cfg = policy_cfg
        self.policy = HelpPolicy(policy_cfg)
        self.opponent = opponent
        self.opponent_params = sh.replicate(opponent_params, self.mesh)
        self.cache = bool(cache)  # per-frame opponent codes in the rollout (models.networks)
        self._updates: dict[Any, Callable] = {}

    # ---- setup
    def _env_cfg(self, ppo: PPOConfig) -> bconfig.EnvConfig:
        return dataclasses.replace(self.env_config, lambda_e=float(ppo.lambda_e))

    def _reset_all(self, key: jax.Array, n: int, ppo: PPOConfig) -> State:
        cfg = self._env_cfg(ppo)
        return jax.vmap(lambda k: pool_reset(self.bank, cfg, self.pool, k))(
            jax.random.split(key, n)
        )

    def _memory(self, obs) -> OpponentMemory | None:
        if self.opponent is None:
            return None
        return init_memory(self.opponent, obs, cached=self.cache, heads=False)

    def init_params(self, key: jax.Array, env_state: State) -> Any:
        obs = env_state.obs
        b = obs.step.shape[0]
        carry, start = zero_carry(self.policy_cfg, b), jnp.ones(b, bool)
        opp = None
        if self.opponent is not None:
            memory = self._memory(obs)
            _, out = step_memory(self.opponent, self.opponent_params, memory, obs, start)
            opp = opponent_input(self.opponent, out)
        return self.policy.init(key, carry, observation_features(obs), opp, start)

    def reset_envs(self, rs: RunnerState, ppo: PPOConfig, key: jax.Array) -> RunnerState:
        sh.check_divisible(ppo.n_envs, self.mesh, "n_envs")
        env_state = jax.jit(self._reset_all, static_argnums=(1, 2))(key, ppo.n_envs, ppo)
        return self.place(
            rs.replace(
                env=env_state,
                carry=zero_carry(self.policy_cfg, ppo.n_envs),
                memory=self._memory(env_state.obs),
                start=jnp.ones(ppo.n_envs, bool),
                ep_return=jnp.zeros(ppo.n_envs, jnp.float32),
            )
        )

    def layout(self, rs: RunnerState) -> RunnerState:
        """The shardings of a runner state's leaves: the env batch split, the rest replicated."""
        rep, bat = sh.replicated(self.mesh), sh.batch_sharding(self.mesh)
        like = lambda tree, s: jax.tree_util.tree_map(lambda _: s, tree)  # noqa: E731
        return RunnerState(
            params=like(rs.params, rep), opt_state=like(rs.opt_state, rep), env=like(rs.env, bat),
            carry=like(rs.carry, bat), memory=like(rs.memory, bat), start=like(rs.start, bat),
            ep_return=like(rs.ep_return, bat), key=like(rs.key, rep),
        )  # fmt: skip

    def place(self, rs: RunnerState) -> RunnerState:
        """`rs` on the mesh (`layout`); arrays already there stay as they are."""
        return jax.device_put(rs, self.layout(rs))

    def init(self, key: jax.Array, ppo: PPOConfig, params: Any = None) -> RunnerState:
        k_env, k_par, k_run = jax.random.split(key, 3)
        probe = jax.jit(self._reset_all, static_argnums=(1, 2))(k_env, 2, ppo)
        if params is None:
            params = self.init_params(k_par, probe)
        opt_state = make_optimizer(ppo).init(params)
        rs = RunnerState(
            params=params, opt_state=opt_state, env=probe, carry=zero_carry(self.policy_cfg, 2),
            memory=None, start=jnp.ones(2, bool), ep_return=jnp.zeros(2), key=k_run,
        )  # fmt: skip
        return self.reset_envs(rs, ppo, k_env)

    # ---- one iteration
    def update(self, rs: RunnerState, ppo: PPOConfig) -> tuple[RunnerState, dict[str, jax.Array]]:
        rs = self.place(rs)
        if ppo not in self._updates:
            sh.check_divisible(ppo.n_envs, self.mesh, "n_envs")
            self._updates[ppo] = jax.jit(
                functools.partial(self._update, ppo=ppo),
                donate_argnums=(0,),
                out_shardings=(self.layout(rs), sh.replicated(self.mesh)),
            )
        return self._updates[ppo](rs, self.bank, self.pool, self.opponent_params)

    def _policy_step(self, params, opp_params, carry, memory, start, obs):
        f, opp, _, carry, memory, logits, value = policy_step(
            self.policy, self.opponent, params, opp_params, carry, memory, start, obs
        )
        return f, opp, carry, memory, logits, value

    def rollout(self, rs: RunnerState, ppo: PPOConfig):
        """Jitted rollout alone: (state, trajectory [T, B], initial LSTM state, last value)."""
        key = ("rollout", ppo)
        rs = self.place(rs)
        if key not in self._updates:
            self._updates[key] = jax.jit(functools.partial(self._rollout, ppo=ppo))
        return self._updates[key](rs, self.bank, self.pool, self.opponent_params)

    def sequence_outputs(self, params, traj: Transition, carry0):
        """Re-scan the policy over a trajectory's steps from `carry0` with its `start` flags:
        (logits, values) [T, B, ...] (what the PPO loss differentiates)."""

        def scan_fn(c, x):
            f, opp, start = x
            c, logits, value = self.policy.apply(params, c, f, opp, start)
            return c, (logits, value)

        return jax.lax.scan(scan_fn, carry0, (traj.feats, traj.opp, traj.start))[1]

    def _rollout(self, rs: RunnerState, bank, pool, opp_params, *, ppo: PPOConfig):
        cfg = self._env_cfg(ppo)
        B, T = ppo.n_envs, ppo.n_steps
        step_env = jax.vmap(lambda s, a, k: pool_step(bank, cfg, pool, s, a, k))

        def env_step(r: RunnerState, key):
            k_act, k_env = jax.random.split(key)
            f, opp, carry, memory, logits, value = self._policy_step(
                r.params, opp_params, r.carry, r.memory, r.start, r.env.obs
            )
            action = jax.random.categorical(k_act, logits).astype(jnp.int32)
            logp = jnp.take_along_axis(jax.nn.log_softmax(logits), action[:, None], 1)[:, 0]
            cont, nxt = step_env(r.env, action, jax.random.split(k_env, B))
            done = nxt.terminated | nxt.truncated
            ret = r.ep_return + nxt.reward
            info = nxt.info
            tr = Transition(
                feats=f, opp=opp, start=r.start, action=action, logp=logp, value=value,
                reward=nxt.reward, done=done, ep_return=ret, success=nxt.terminated,
                helper_goals=info["helper_goals"], helper_necessary=info["helper_necessary_goals"],
                n_necessary=info["n_necessary"],
            )  # fmt: skip
            r = r.replace(
                env=cont, carry=carry, memory=memory, start=done,
                ep_return=jnp.where(done, 0.0, ret),
            )  # fmt: skip
            return r, tr

        key, k_roll = jax.random.split(rs.key)
        carry0 = rs.carry
        rs, traj = jax.lax.scan(env_step, rs, jax.random.split(k_roll, T))
        *_, last_value = self._policy_step(
            rs.params, opp_params, rs.carry, rs.memory, rs.start, rs.env.obs
        )
        return rs.replace(key=key), traj, carry0, last_value

    def _update(self, rs: RunnerState, bank, pool, opp_params, *, ppo: PPOConfig):
        tx = make_optimizer(ppo)
        B = ppo.n_envs
        rs, traj, carry0, last_value = self._rollout(rs, bank, pool, opp_params, ppo=ppo)
        key, k_upd = jax.random.split(rs.key)

        adv = gae(traj.reward, traj.value, traj.done, last_value, ppo)
        targets = adv + traj.value

        def loss_fn(params, mb, c0, mb_adv, mb_targets):
            logits, value = self.sequence_outputs(params, mb, c0)
            return ppo_loss(logits, value, mb.action, mb.logp, mb.value, mb_adv, mb_targets, ppo)

        grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

        def epoch(carry, key):
            params, opt_state = carry
            perm = jax.random.permutation(key, B).reshape(ppo.minibatches, -1)

            def minibatch(carry, idx):
                params, opt_state = carry
                # [T, b, ...], the minibatch's envs split over the devices like the batch's
                sel = lambda x: sh.constrain_batch(jnp.take(x, idx, axis=1), self.mesh, 1)  # noqa: E731
                mb = jax.tree_util.tree_map(sel, traj)
                c0 = sh.constrain_batch(jax.tree_util.tree_map(lambda c: c[idx], carry0), self.mesh)
                (_, aux), grads = grad_fn(params, mb, c0, sel(adv), sel(targets))
                updates, opt_state = tx.update(grads, opt_state, params)
                return (optax.apply_updates(params, updates), opt_state), aux

            return jax.lax.scan(minibatch, (params, opt_state), perm)

        (params, opt_state), aux = jax.lax.scan(
            epoch, (rs.params, rs.opt_state), jax.random.split(k_upd, ppo.epochs)
        )
        rs = rs.replace(params=params, opt_state=opt_state, key=key)

        done = traj.done.astype(jnp.float32)
        n_done = done.sum()
        per_ep = lambda x: (x * done).sum() / jnp.maximum(n_done, 1.0)  # noqa: E731
        h = traj.helper_goals.astype(jnp.float32)
        hn = traj.helper_necessary.astype(jnp.float32)
        succ = traj.success.astype(jnp.float32)
        pg, vl, ent, kl = (x.mean() for x in aux)
        metrics = {
            "episodes": n_done,
            "return": per_ep(traj.ep_return),
            "success": per_ep(succ),
            "hn": per_ep(succ * jnp.where(h > 0, hn / jnp.maximum(h, 1.0), 0.0)),
            "helper_goals": per_ep(h),
            "unnecessary_goals": per_ep(h - hn),
            "reward_per_step": traj.reward.mean(),
            "policy_loss": pg,
            "value_loss": vl,
            "entropy": ent,
            "approx_kl": kl,
        }
        return rs, metrics


def metrics_to_host(m: dict[str, jax.Array]) -> dict[str, float]:
    return {k: float(v) for k, v in jax.device_get(m).items()}


def kitchen_env(
    kitchens: Sequence[int], config: bconfig.EnvConfig | None = None
) -> kenv.SmartHelpEnv:
    return kenv.SmartHelpEnv(list(kitchens), config)
