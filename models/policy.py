"""The helping policy (paper section 4.2, supp. "Helping Model"; SPEC 10): an actor-critic over the
helper-observation features and, for the BaseModel variants, the frozen opponent model's latent goal
and capability features.

    features (+ goal feature + capability feature) -> linear + ReLU -> LSTM(512) -> policy / value

One step at a time (`HelpPolicy.__call__(carry, features, opponent, start)`); the caller scans it
over time. `start` marks the first step of an episode: the LSTM state is zeroed there *before* the
step, so no memory leaks across episode boundaries (the same function is used in rollouts, in the
PPO update's re-scan and by the evaluation adapter). `core="mlp"` replaces the LSTM by a dense layer
(the End2end baselines: "actions directly from the observation with MLPs").

Entity encoder: each slot's features and type embeddings go through a shared MLP; the observation
vector is the masked mean and max over present slots plus the agent rows.

Policy head (a documented deviation from the paper's single linear layer over its 373 type-level
actions): our actions address entity *instances* by slot, and a slot means a different entity in
every kitchen, so a flat linear head over slots cannot transfer to unseen kitchens. The head scores
each (verb, slot) pair from the LSTM output and that slot's encoding (a pointer head), plus one Wait
logit; the logits are masked with the observation's action mask. The value head is linear on the
LSTM output.
"""

from __future__ import annotations

import dataclasses

import flax.linen as nn
import jax
import jax.numpy as jnp

from benchmark import catalogue as cat
from benchmark.world import types as T
from models.features import Features

N = cat.N_SLOTS
N_TARGET_VERBS = len(T.VERBS) - 1  # verbs with a target slot (all but Wait)
NEG = -1e9  # masked logit (finite so that log-softmax stays finite)


@dataclasses.dataclass(frozen=True)
class PolicyConfig:
    """Architecture of the helping policy (recorded in every config file and checkpoint)."""

    core: str = "lstm"  # "lstm" (BaseModel, ours) or "mlp" (End2end)
    hidden: int = 512  # LSTM width (paper: 512)
    slot_width: int = 128  # per-slot encoder width
    type_embed: int = 32
    use_goal: bool = True  # feed the opponent model's goal feature
    use_capability: bool = True  # feed the opponent model's capability feature

    @classmethod
    def from_dict(cls, d: dict) -> PolicyConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown policy settings {sorted(unknown)}; valid: {sorted(known)}")
        if d.get("core", "lstm") not in ("lstm", "mlp"):
            raise ValueError(f"policy core must be 'lstm' or 'mlp', got {d['core']!r}")
        return cls(**d)


def zero_carry(cfg: PolicyConfig, batch: int) -> tuple[jax.Array, jax.Array]:
    """The LSTM state (c, h) at the start of an episode (also carried, unused, by the MLP core)."""
    return jnp.zeros((batch, cfg.hidden), jnp.float32), jnp.zeros((batch, cfg.hidden), jnp.float32)


class SlotEncoder(nn.Module):
    width: int
    type_embed: int

    @nn.compact
    def __call__(self, f: Features) -> tuple[jax.Array, jax.Array]:
        emb = nn.Embed(cat.N_TYPES, self.type_embed, name="type")
        x = jnp.concatenate([f.slot, emb(f.slot_type), emb(f.slot_parent_type)], axis=-1)
        x = nn.relu(nn.Dense(self.width)(x))
        x = nn.relu(nn.Dense(self.width)(x))  # [B, N, W]
        present = (f.slot_type > 0)[..., None]
        count = jnp.maximum(jnp.sum(present, axis=-2), 1)
        mean = jnp.sum(jnp.where(present, x, 0.0), axis=-2) / count
        mx = jnp.max(jnp.where(present, x, 0.0), axis=-2)  # x >= 0 after ReLU
        return x, jnp.concatenate([mean, mx], axis=-1)


class HelpPolicy(nn.Module):
    """One step of the actor-critic: (carry, features, opponent features, start) -> (carry, logits,
    value). `opponent` is [B, D] (goal and/or capability feature, concatenated) or None."""

    cfg: PolicyConfig

    @nn.compact
    def __call__(
        self,
        carry: tuple[jax.Array, jax.Array],
        f: Features,
        opponent: jax.Array | None,
        start: jax.Array,
    ) -> tuple[tuple[jax.Array, jax.Array], jax.Array, jax.Array]:
        cfg = self.cfg
        slots, pooled = SlotEncoder(cfg.slot_width, cfg.type_embed, name="slots")(f)
        parts = [pooled, f.agents]
        if opponent is not None:
            parts.append(opponent.astype(jnp.float32))
        x = nn.relu(nn.Dense(cfg.hidden, name="embed")(jnp.concatenate(parts, axis=-1)))
        keep = (~start)[:, None].astype(jnp.float32)
        carry = jax.tree_util.tree_map(lambda c: c * keep, carry)  # episode start: fresh memory
        if cfg.core == "lstm":
            carry, h = nn.OptimizedLSTMCell(cfg.hidden, name="lstm")(carry, x)
        else:
            h = nn.relu(nn.Dense(cfg.hidden, name="mlp")(x))
        value = nn.Dense(1, name="value")(h)[..., 0]
        # Pointer head: score (verb, slot) from the LSTM output and the slot's encoding.
        q = nn.Dense(cfg.slot_width, name="query")(h)[:, None, :]
        z = nn.relu(nn.Dense(cfg.slot_width, name="pair")(slots) + q)
        verb_logits = nn.Dense(N_TARGET_VERBS, name="verb")(z)  # [B, N, 6]
        wait = nn.Dense(1, name="wait")(h)  # [B, 1]
        logits = jnp.concatenate([wait, jnp.swapaxes(verb_logits, -1, -2).reshape(-1, 6 * N)], -1)
        logits = jnp.where(f.mask, logits, NEG)
        return carry, logits, value
