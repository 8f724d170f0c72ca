"""The functional Smart Help environment on the world kernel: `reset` and `step` as pure functions.

    env = SmartHelpEnv(kitchens=[20, 21])
    ep = env.episode(make_episode(load_kitchen(20), "MakeBreakfast", "height", seed=0))
    state = env.reset(jax.random.key(0), ep)
    state = env.step(state, action)          # jit/vmap-able; the main agent acts inside the step

One step = the main agent's expert sub-action, then the helper's (conflicts over the same object go
to the main agent; if the main agent's sub-action finishes the task the helper's is skipped). Goal
progress is updated after each sub-action. `terminated` (task done) and `truncated` (step limit
reached first) are distinct; stepping an ended episode is a no-op with zero reward.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from benchmark import catalogue as cat
from benchmark import config
from benchmark.kitchens.kitchen import Kitchen
from benchmark.world import rules
from benchmark.world import types as T
from benchmark.world.bank import KitchenBank, build_bank
from benchmark.world.episodes import Episode
from benchmark.world.observe import observe
from benchmark.world.state import EpisodeArrays, State, World

N, G = cat.N_SLOTS, config.MAX_GOALS
HELPER_CAPABILITY = jnp.asarray(config.HELPER_CAPABILITY, jnp.float32)


def episode_arrays(bank: KitchenBank, episodes: Episode | Sequence[Episode]) -> EpisodeArrays:
    """Device arrays of one episode, or of a sequence stacked along a leading batch axis."""
    single = isinstance(episodes, Episode)
    eps = [episodes] if single else list(episodes)
    if not eps:
        raise ValueError("no episodes given")
    rows = np.asarray([bank.row_of(e.kitchen_id) for e in eps], np.int32)
    etype = np.asarray(bank.entity_type)[rows]
    st = lambda f, dt: np.stack([np.asarray(getattr(e, f), dt) for e in eps])  # noqa: E731
    sc = lambda f: np.asarray([getattr(e, f) for e in eps], np.int32)  # noqa: E731
    arrays = EpisodeArrays(
        row=rows,
        kitchen_id=sc("kitchen_id"),
        task_id=np.asarray([e.task_id for e in eps], np.int32),
        capability_type_id=np.asarray([e.capability_type_id for e in eps], np.int32),
        capability=st("capability", np.float32),
        entity_type=etype.astype(np.int32),
        init_parent=st("init_parent", np.int32),
        init_spot=st("init_spot", np.int32),
        init_open=st("init_open", bool),
        init_on=st("init_on", bool),
        agent_cell=st("agent_cell", np.int32),
        agent_yaw=st("agent_yaw", np.float32),
        goals=st("goals", np.int32),
        n_goals=sc("n_goals"),
        necessary=st("necessary", bool),
        cook_target=sc("cook_target"),
        in_force_at=np.zeros((len(eps), G, G + 1), bool),  # filled in by reset
    )
    arrays = jax.tree_util.tree_map(jnp.asarray, arrays)
    return jax.tree_util.tree_map(lambda x: x[0], arrays) if single else arrays


def keep_where(pred: jax.Array, a, b):
    """Pytree select: a where pred else b."""
    return jax.tree_util.tree_map(lambda x, y: jnp.where(pred, x, y), a, b)


def _metrics_info(ep: EpisodeArrays, w: World) -> dict[str, jnp.ndarray]:
    achieved = jnp.arange(G) < w.pointer
    by_helper = achieved & (w.credit == T.HELPER)
    return {
        "goals_achieved": w.pointer,
        "n_goals": ep.n_goals,
        "helper_goals": jnp.sum(by_helper).astype(jnp.int32),
        "helper_necessary_goals": jnp.sum(by_helper & ep.necessary).astype(jnp.int32),
        "main_goals": jnp.sum(achieved & (w.credit == T.MAIN)).astype(jnp.int32),
        "n_necessary": jnp.sum(ep.necessary & (jnp.arange(G) < ep.n_goals)).astype(jnp.int32),
        "credit": w.credit,
        "necessary": ep.necessary,
        "done": w.done,
    }


def initial_world(ep: EpisodeArrays, lambda_e: float) -> World:
    """The world at the start of an episode (`ep.in_force_at` must be filled in)."""
    zeros2 = jnp.zeros(2, jnp.int32)
    w = World(
        parent=ep.init_parent,
        spot=ep.init_spot,
        holder=jnp.zeros(N, jnp.int32),
        is_open=ep.init_open,
        is_on=ep.init_on,
        is_cooked=jnp.zeros(N, bool),
        agent_cell=ep.agent_cell,
        agent_yaw=ep.agent_yaw,
        held=jnp.full(2, -1, jnp.int32),
        last_action=zeros2,
        last_success=jnp.ones(2, bool),
        last_path=zeros2,
        pointer=jnp.zeros((), jnp.int32),
        maker=jnp.zeros(G, jnp.int32),
        credit=jnp.zeros(G, jnp.int32),
        paid=jnp.zeros(G, bool),
        step=jnp.zeros((), jnp.int32),
        done=jnp.zeros((), bool),
    )
    # Goals true from the start are achieved (credited to nobody) before anyone acts.
    w, _, _ = rules.update_progress(ep, w, rules.goal_conditions(ep, w), T.NOBODY, lambda_e)
    return w.replace(done=rules.task_done(ep, w))


def reset(bank: KitchenBank, cfg: config.EnvConfig, key: jax.Array, ep: EpisodeArrays) -> State:
    """Initial state of an episode. The kernel is deterministic given the episode; `key` is kept in
    the functional signature for wrappers that randomise."""
    del key
    ep = ep.replace(in_force_at=rules.in_force_table(ep.goals, ep.n_goals))
    w = initial_world(ep, cfg.lambda_e)
    zeros2 = jnp.zeros(2, jnp.int32)
    info = {
        "main_action": jnp.zeros((), jnp.int32),
        "main_success": jnp.ones((), bool),
        "helper_success": jnp.ones((), bool),
        "path_length": zeros2,
        **_metrics_info(ep, w),
    }
    return State(
        world=w,
        episode=ep,
        obs=observe(bank, ep, w, cfg),
        reward=jnp.zeros((), jnp.float32),
        terminated=w.done,
        truncated=jnp.zeros((), bool),
        info=info,
    )


def step(bank: KitchenBank, cfg: config.EnvConfig, state: State, action: jax.Array) -> State:
    """One intentional step: main agent's expert sub-action, then the helper's `action`."""
    ep, w0 = state.episode, state.world
    lam = cfg.lambda_e
    cond0 = rules.goal_conditions(ep, w0)
    main_action = rules.expert_action(bank, ep, w0)
    w1, main_ok, moved = rules.apply_action(bank, ep, w0, 0, main_action, ep.capability, -1)
    w1, r_main, _ = rules.update_progress(ep, w1, cond0, T.MAIN, lam)
    done_by_main = rules.task_done(ep, w1)
    cond1 = rules.goal_conditions(ep, w1)
    w2, helper_ok, _ = rules.apply_action(bank, ep, w1, 1, action, HELPER_CAPABILITY, moved)
    w2, r_helper, _ = rules.update_progress(ep, w2, cond1, T.HELPER, lam)
    w2 = jax.tree_util.tree_map(lambda a, b: jnp.where(done_by_main, a, b), w1, w2)
    helper_ok = helper_ok | done_by_main
    r_helper = jnp.where(done_by_main, 0.0, r_helper)

    done = rules.task_done(ep, w2)
    n_step = w0.step + 1
    truncated = (n_step >= cfg.max_steps) & ~done
    w2 = w2.replace(step=n_step, done=done)
    reward = (
        config.REWARD_STEP
        + jnp.where(helper_ok, 0.0, config.REWARD_FAILED_ACTION)
        + r_main
        + r_helper
        + jnp.where(truncated, config.REWARD_NOT_DONE, 0.0)
    ).astype(jnp.float32)
    # An ended episode stays as it was. Select the (small) world and scalars only, then observe the
    # selected world once: selecting whole states (episode, observation) costs more than a step.
    # (With auto-reset the incoming state is never an ended one: its world was already reset.)
    ended = jnp.zeros((), bool) if cfg.auto_reset else state.terminated | state.truncated
    keep = lambda old, new: jax.tree_util.tree_map(lambda a, b: jnp.where(ended, a, b), old, new)  # noqa: E731
    w_out = keep(w0, w2)
    info = {
        "main_action": main_action,
        "main_success": main_ok,
        "helper_success": helper_ok,
        "path_length": w2.last_path,
    }
    info = {**keep({k: state.info[k] for k in info}, info), **_metrics_info(ep, w_out)}
    if (
        cfg.auto_reset
    ):  # Brax-style: flags and info of this step, world/obs of the restarted episode
        restart = done | truncated
        w_out = keep_where(restart, initial_world(ep, cfg.lambda_e), w_out)
    return State(
        world=w_out,
        episode=ep,
        obs=observe(bank, ep, w_out, cfg),
        reward=jnp.where(ended, 0.0, reward).astype(jnp.float32),
        terminated=done if cfg.auto_reset else state.terminated | (~ended & done),
        truncated=truncated if cfg.auto_reset else state.truncated | (~ended & truncated),
        info=info,
    )


class KitchenSet:
    """The kitchens a backend runs on, with the lookups every backend offers (kernel, physics,
    MJX): the loaded records, their bank, `kitchen(id)`, `episode(...)`, `n_actions`."""

    def __init__(self, kitchens: Sequence[int | Kitchen]):
        from benchmark.kitchens import load_kitchen

        self.kitchens = [k if isinstance(k, Kitchen) else load_kitchen(k) for k in kitchens]
        self.bank = build_bank(self.kitchens)

    def kitchen(self, kitchen_id: int) -> Kitchen:
        return self.kitchens[self.bank.row_of(kitchen_id)]

    def episode(self, episodes: Episode | Sequence[Episode]) -> EpisodeArrays:
        return episode_arrays(self.bank, episodes)

    @property
    def n_actions(self) -> int:
        return T.N_ACTIONS


class SmartHelpEnv(KitchenSet):
    """The kernel environment over a bank of kitchens.

    `reset(key, episode)` and `step(state, action)` are pure functions of their arguments and of the
    environment's fixed kitchen bank and config: safe to `jax.jit` and `jax.vmap`.
    """

    def __init__(
        self,
        kitchens: Sequence[int | Kitchen] = tuple(range(30)),
        env_config: config.EnvConfig | None = None,
        **config_overrides,
    ):
        self.config = config.env_config(env_config, **config_overrides)
        super().__init__(kitchens)
        self._reset = jax.jit(functools.partial(reset, cfg=self.config))
        self._step = jax.jit(functools.partial(step, cfg=self.config))

    def reset(self, key: jax.Array, episode: EpisodeArrays | Episode) -> State:
        if isinstance(episode, Episode):
            episode = self.episode(episode)
        return self._reset(self.bank, key=key, ep=episode)

    def step(self, state: State, action) -> State:
        if isinstance(action, int | np.integer):
            T.decode_action(int(action))  # raises a clear error outside the table
        return self._step(self.bank, state=state, action=jnp.asarray(action, jnp.int32))


def _wait_policy(obs) -> jax.Array:
    return jnp.zeros((), jnp.int32)


def rollout(
    env: SmartHelpEnv, episodes: EpisodeArrays, policy=None, steps: int | None = None
) -> State:
    """Run batched episodes to the step limit with a helper `policy(obs) -> action` (default: Wait).

    Returns the final states (batched). Compiled once per (environment, policy, steps, batch shape).
    """
    steps = steps or env.config.max_steps
    policy = policy or _wait_policy
    cache = env.__dict__.setdefault("_rollouts", {})
    if (policy, steps) not in cache:
        cfg = env.config

        @jax.jit
        def run(bank, eps):
            def one(ep):
                s = reset(bank, cfg, jax.random.key(0), ep)

                def body(s, _):
                    return step(bank, cfg, s, policy(s.obs)), None

                return jax.lax.scan(body, s, None, length=steps)[0]

            return jax.vmap(one)(eps)

        cache[(policy, steps)] = run
    # Pad the batch to a power of two (>= 16) so few batch shapes are ever compiled.
    n = int(episodes.row.shape[0])
    size = max(16, 1 << (n - 1).bit_length())
    padded = jax.tree_util.tree_map(
        lambda x: jnp.concatenate([x, jnp.repeat(x[:1], size - n, axis=0)]), episodes
    )
    final = cache[(policy, steps)](env.bank, padded)
    return jax.tree_util.tree_map(lambda x: x[:n], final)
