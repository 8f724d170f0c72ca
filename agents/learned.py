"""The learned helpers (SPEC 10; paper Table 1 and 2): `ours` (BaseModel-PL λe = 1), the ablations
`basemodel`, `basemodel_wo_capability`, `basemodel_lambda1`, `basemodel_pl_lambda0`, and the
End2end baselines `end2end_lambda0`, `end2end_lambda1`.

Each loads its committed checkpoint `models/checkpoints/policy_<name>.msgpack` (written by
`benchmark train policy --config models/configs/policy/<name>.json`) and, for the BaseModel
variants, the frozen opponent model. Between `act` calls the agent keeps the LSTM state and the
5-frame observation window (oldest first) that feeds the opponent model; `reset` clears both, so
no memory crosses episodes. Actions are the argmax of the masked policy (`sample=true` draws from
it instead, seeded per episode like the other stochastic agents).

    benchmark run --agent ours --seeds 3
    benchmark run --agent basemodel --agent-arg checkpoint=results/policy/basemodel/policy_basemodel.msgpack
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from agents.base import Helper
from agents.baselines import check_seed, episode_rng
from agents.registry import register
from benchmark.world import types as T
from benchmark.world.public import EpisodeInfo

CHECKPOINT_DIR = Path(__file__).resolve().parents[1] / "models" / "checkpoints"
_OPPONENTS: dict[Any, Any] = {}  # opponent entry (json) -> (spec, params): loaded once a process
_STEPS: dict[Any, Any] = {}  # (policy checkpoint file identity, reference) -> jitted act step


def _opponent(entry: dict | None):
    import json

    from models.checkpoint import make_opponent

    k = json.dumps(entry, sort_keys=True)
    if k not in _OPPONENTS:
        _OPPONENTS[k] = make_opponent(entry)
    return _OPPONENTS[k]


def _act_step(policy_cfg, params, opp_spec, opp_params):
    """The optimised jitted act step: (LSTM state, opponent memory, start, numpy observation, key,
    sample) -> (action, next key, LSTM state, memory, belief heads [concatenated] or None).

    * One opponent forward (cached per frame, `models.networks`) serves both the policy input and
      the beliefs.
    * Both networks' parameters are baked into the compiled function as constants. XLA compiles
      the dots of constant weights faster (the policy step: ~0.6 ms instead of ~2 ms on this CPU)
      and without ~180 argument leaves to check per call; and constant weights are what the `om`
      predictor's forward uses, whose last bits the recorded beliefs must reproduce (dots of
      argument weights round differently).
    * The key is split inside (as `jax.random.split` outside would)."""
    import jax
    import jax.numpy as jnp

    from models.networks import belief_heads, concat_belief_heads, policy_step
    from models.policy import HelpPolicy

    policy = HelpPolicy(policy_cfg)

    def step(carry, memory, start, obs, key, sample):
        key, sub = jax.random.split(key)
        obs = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], obs)
        *_, out, carry, memory, logits, _ = policy_step(
            policy, opp_spec, params, opp_params, carry, memory, start, obs
        )
        action = jnp.where(
            sample, jax.random.categorical(sub, logits[0]), jnp.argmax(logits[0])
        ).astype(jnp.int32)
        heads = None if out is None else concat_belief_heads(belief_heads(out))
        return action, key, carry, memory, heads

    return jax.jit(step)


def _reference_step(policy_cfg, opp_spec):
    """The unoptimised act step (the code before issue 22): parameters as arguments, the opponent
    model on the whole window; (params, opponent params, LSTM state, memory, start, observation,
    key, sample) -> (action, LSTM state, memory)."""
    import jax
    import jax.numpy as jnp

    from models.networks import policy_step
    from models.policy import HelpPolicy

    policy = HelpPolicy(policy_cfg)

    def step(params, opp_params, carry, memory, start, obs, key, sample):
        obs = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], obs)
        *_, carry, memory, logits, _ = policy_step(
            policy, opp_spec, params, opp_params, carry, memory, start, obs
        )
        action = jnp.where(
            sample, jax.random.categorical(key, logits[0]), jnp.argmax(logits[0])
        ).astype(jnp.int32)
        return action, carry, memory

    return jax.jit(step)


class LearnedHelper(Helper):
    """A trained helping policy loaded from its checkpoint (see the module docstring).

    `reference=True` runs the unoptimised inference path that the optimised one must reproduce
    (tests/test_inference_cache.py, bench/eval_wall.py): the opponent model on the whole window
    every step, and a second forward of it (the `om` predictor's own) for the beliefs."""

    variant: ClassVar[str] = ""

    def __init__(
        self,
        checkpoint: str | None = None,
        seed: int = 0,
        sample: bool = False,
        reference: bool = False,
    ):
        import jax

        from models.checkpoint import read_policy
        from models.policy import PolicyConfig, zero_carry

        path = Path(checkpoint) if checkpoint else CHECKPOINT_DIR / f"policy_{self.variant}.msgpack"
        cfg, params, self.meta = read_policy(path)
        self.checkpoint = str(path)
        self.policy_cfg = PolicyConfig.from_dict(cfg["policy"])
        self.params = {"params": params["params"]} if "params" in params else params
        self.opp_spec, self.opp_params = _opponent(cfg.get("opponent"))
        self.reference = bool(reference)
        # One compiled step per checkpoint file and path (the optimised one holds the weights).
        st = path.resolve().stat()
        k = (str(path.resolve()), st.st_size, st.st_mtime_ns, self.reference)
        if k not in _STEPS:
            _STEPS[k] = (
                _reference_step(self.policy_cfg, self.opp_spec)
                if self.reference
                else _act_step(self.policy_cfg, self.params, self.opp_spec, self.opp_params)
            )
        self._step = _STEPS[k]
        self._zero = zero_carry(self.policy_cfg, 1)
        self.seed = check_seed(seed, "seed")
        self.sample = bool(sample)
        self.episode_seed = 0  # set by the runner before each reset
        self._key = jax.random.key(0)
        self._opp_entry = cfg.get("opponent")
        self._beliefs = None  # an OpponentGoalPredictor, made on the first beliefs() call
        self._empty = None  # the opponent memory at an episode's start (made on the first act)
        self._reset_memory()

    def _reset_memory(self) -> None:
        self._carry = self._zero
        self._memory = None
        self._start = True
        # Steps the beliefs predictor has not had yet: observations (reference path) or
        # (observation, belief heads of that step's forward pass).
        self._unseen: list[Any] = []
        if self._beliefs is not None:
            self._beliefs.reset(None)

    def reset(self, episode_info: EpisodeInfo) -> None:
        import jax

        self.episode_info = episode_info
        self._reset_memory()
        rng = episode_rng(self.seed, episode_info.kitchen_id, self.episode_seed)
        self._key = jax.random.key(int(rng.integers(2**31)))

    def act(self, observation: Any) -> int:
        import jax
        import jax.numpy as jnp

        from models.networks import init_memory

        if self._start and self.opp_spec is not None:
            if self.reference:
                batched = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], observation)
                self._memory = init_memory(self.opp_spec, batched, cached=False)
            else:  # all padding, the same every episode: made once, in one compiled call
                if self._empty is None:
                    batched = jax.tree_util.tree_map(lambda x: np.asarray(x)[None], observation)
                    self._empty = jax.jit(functools.partial(init_memory, self.opp_spec))(batched)
                self._memory = self._empty
        start = np.asarray([self._start])
        if self.reference:
            self._key, sub = jax.random.split(self._key)
            action, self._carry, self._memory = self._step(
                self.params, self.opp_params, self._carry, self._memory, start, observation,
                sub, self.sample,
            )  # fmt: skip
            heads = None
        else:
            action, self._key, self._carry, self._memory, heads = self._step(
                self._carry, self._memory, start, observation, self._key, self.sample
            )
        self._start = False
        if self.opp_spec is not None:
            self._unseen.append(observation if heads is None else (observation, heads))
        a = int(np.asarray(action))
        if not 0 <= a < T.N_ACTIONS:
            raise ValueError(f"policy returned action {a}, outside 0..{T.N_ACTIONS - 1}")
        return a

    def beliefs(self) -> dict[str, Any] | None:
        """What the policy's frozen opponent model believes now: the goal distribution and the
        capability estimate (the `om` predictor's format, see models/predictor.py), from the
        observations seen so far; None for policies without an opponent model (End2end) or with
        an untrained one. The optimised path hands the predictor the heads of each step's own
        forward pass; the reference path lets the predictor run the model again."""
        entry = self._opp_entry
        if self.opp_spec is None or entry is None or "init" in entry:
            return None
        if self._beliefs is None:
            from models.predictor import OpponentGoalPredictor

            self._beliefs = OpponentGoalPredictor(checkpoint=entry.get("checkpoint"))
        if self.reference:
            for obs in self._unseen:
                self._beliefs.update(obs)
        else:
            from models.networks import split_belief_heads

            for obs, flat in self._unseen:
                self._beliefs.observe(obs, split_belief_heads(flat))
        self._unseen = []
        return {"predictor": "om", **self._beliefs.beliefs()}


VARIANTS = {
    "ours": "full model: BaseModel-PL lambda_e=1 (opponent model + LSTM, progressive learning), "
    "fine-tuned on protocol v2",
    "ours_v1": "the full model as trained on protocol v1 (the checkpoint ours is fine-tuned from)",
    "basemodel": "ablation: BaseModel (opponent model + LSTM, lambda_e=0)",
    "basemodel_wo_capability": "ablation: BaseModel without the capability feature",
    "basemodel_lambda1": "ablation: BaseModel trained with lambda_e=1 only",
    "basemodel_pl_lambda0": "ablation: BaseModel-PL with lambda_e=0 in phase 2",
    "end2end_lambda0": "End2end: MLP policy from the observation, PPO, lambda_e=0",
    "end2end_lambda1": "End2end: MLP policy from the observation, PPO, lambda_e=1",
}

for _name, _desc in VARIANTS.items():
    _cls = type(f"Learned_{_name}", (LearnedHelper,), {"variant": _name, "name": _name})
    register(_name, _cls, description=_desc)
