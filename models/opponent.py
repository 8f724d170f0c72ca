"""The opponent model (issue 5 part 2; SPEC 10; paper sec. 4.1 and supp. "Opponent Modeling Module").

Infers the main agent's current goal (kind, object slot, receptacle slot) and its capability from a
window of W = 5 consecutive helper observations. The window is an explicit input (never a hidden
buffer): `window` is the kernel's `benchmark.world.observe.Observation` with every leaf stacked to
[B, W, ...] (oldest frame first) and `frame_valid` bool [B, W] flags real frames (False = padding
before the episode's first step). Every input feature is computed from Observation fields inside
`featurize`, a pure jittable function, so a PPO rollout can call the model on device in `lax.scan`.

Architecture (widths in `OpponentConfig`, defaults = the paper's where it gives them):

* per-entity encoder: embeddings of type and parent type, small MLPs of height, mass, position,
  distances (to the helper, to the main agent) and boolean flags (present, visible, visible to main,
  picked up, open, cooked, on, and whether the entity is an agent's held object or last action
  target) -> 7 x 32 = 224 -> width 128;
* object transformer (4 layers, 8 heads, width 128, dropout 0.2) over [object token, 48 entity
  slots] with a padding mask (absent slots are never attended to); the object token's output is the
  frame's object feature;
* agent encoder per agent (held type, last verb, success, position, yaw, visibility); the frame's
  state feature = MLP(object feature, main agent, helper agent, step);
* window: the W state features (padding frames replaced by a learned pad vector) are concatenated
  and mapped by an MLP to the 128-wide time feature;
* two separate temporal transformers (goal, capability; 4 layers, 2 heads, MLP 256, dropout 0.1)
  over [time feature, W frame tokens + frame position embedding] with the frame mask; token 0 of each
  is the goal feature / capability feature (the latents the helping policy consumes);
* heads: goal kind (9, `types.GOAL_KINDS` order), object and receptacle as pointer logits over the
  entity slots (query from the goal feature, keys from each slot's object-transformer outputs over
  the window; masked to present entities), capability vector (6, sigmoid) and capability type (7,
  `config.CAPABILITY_TYPES`).

No operation mixes samples (LayerNorm, no BatchNorm), so a sample's output is independent of the
rest of its batch. `load_opponent()` reads the committed checkpoint
`models/checkpoints/opponent_v1.msgpack`.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization, struct

from benchmark import catalogue as cat
from benchmark import config
from benchmark.world import types as T
from benchmark.world.observe import AgentView, Observation

N_SLOTS = cat.N_SLOTS
N_GOAL_KINDS = len(T.GOAL_KINDS)
N_CAPABILITY_TYPES = len(config.CAPABILITY_TYPES)
WINDOW = 5
CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"
DEFAULT_CHECKPOINT = CHECKPOINT_DIR / "opponent_v1.msgpack"
CHECKPOINT_FORMAT = "smart-help-opponent-model"
CHECKPOINT_VERSION = 1
NEG = -1e9  # logit of masked slots (finite, so a softmax over them never yields NaN)
_RETRAIN = "retrain with `benchmark train opponent` (see docs/opponent.md)"


@dataclasses.dataclass(frozen=True)
class OpponentConfig:
    """Model widths. Defaults follow the paper's supplementary where it states a number."""

    embed: int = 32  # per-property feature width (7 properties -> 224)
    width: int = 128  # object-transformer width
    obj_layers: int = 4
    obj_heads: int = 8
    obj_mlp: int = 256
    obj_dropout: float = 0.2
    agent: int = 64  # per-agent feature width
    state: int = 128  # per-frame state feature and time feature width
    time_layers: int = 4  # each of the two temporal transformers (goal, capability)
    time_heads: int = 2
    time_mlp: int = 256
    time_dropout: float = 0.1
    head: int = 128  # goal / object / receptacle / capability head widths
    window: int = WINDOW

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> OpponentConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown opponent model config keys: {', '.join(sorted(unknown))}")
        return cls(**d)


@struct.dataclass
class OpponentOutput:
    """What the opponent model infers for each window of the batch."""

    goal_kind_logits: jnp.ndarray  # [B, 9] types.GOAL_KINDS
    object_logits: jnp.ndarray  # [B, N_SLOTS], NEG at absent slots
    receptacle_logits: jnp.ndarray  # [B, N_SLOTS], NEG at absent slots
    capability: jnp.ndarray  # [B, 6] in [0, 1] (height, weight, open, close, toggle_on, off)
    capability_type_logits: jnp.ndarray  # [B, 7] config.CAPABILITY_TYPES
    goal_feature: jnp.ndarray  # [B, Dg]
    capability_feature: jnp.ndarray  # [B, Dc]


@struct.dataclass
class Features:
    """Model inputs derived from an observation window (all [B, W, ...])."""

    entity_type: jnp.ndarray  # int32 [B, W, N]
    parent_type: jnp.ndarray  # int32 [B, W, N]
    height: jnp.ndarray  # float [B, W, N, 1]
    mass: jnp.ndarray  # float [B, W, N, 1]
    position: jnp.ndarray  # float [B, W, N, 3]
    distance: jnp.ndarray  # float [B, W, N, 3] (to helper, to main, main visible)
    flags: jnp.ndarray  # float [B, W, N, 12]
    present: jnp.ndarray  # bool [B, W, N] entity present and frame valid
    agent_held: jnp.ndarray  # int32 [B, W, 2] (main, helper)
    agent_verb: jnp.ndarray  # int32 [B, W, 2]
    agent_success: jnp.ndarray  # float [B, W, 2, 1]
    agent_position: jnp.ndarray  # float [B, W, 2, 3]
    agent_rotation: jnp.ndarray  # float [B, W, 2, 2] (cos, sin of yaw)
    agent_visible: jnp.ndarray  # float [B, W, 2, 1]
    step: jnp.ndarray  # float [B, W, 1] step / MAX_STEPS
    frame_valid: jnp.ndarray  # bool [B, W]


def featurize(window: Observation, frame_valid: jnp.ndarray) -> Features:
    """Pure, jittable: model features of a window of observations (leaves [B, W, ...])."""
    f32 = jnp.float32
    fv = jnp.asarray(frame_valid, bool)
    slots = jnp.arange(N_SLOTS)
    main, helper = window.main, window.helper
    present = jnp.asarray(window.present, bool) & fv[..., None]

    def slot_is(ref):  # [B, W] slot refs -> [B, W, N] one-hot (ref -1 -> all False)
        return jnp.asarray(ref)[..., None] == slots

    main_vis = jnp.asarray(main.visible, bool)
    d_main = jnp.sqrt(jnp.sum((window.position[..., :2] - main.position[..., None, :2]) ** 2, -1))
    d_main = jnp.where(main_vis[..., None], d_main, 0.0)
    distance = jnp.stack(
        [window.distance, d_main, jnp.broadcast_to(main_vis[..., None], d_main.shape)], -1
    ).astype(f32)
    flags = jnp.stack(
        [
            present,
            window.visible,
            window.visible_to_main,
            window.is_picked_up,
            window.is_open,
            window.is_cooked,
            window.is_on,
            slot_is(main.held_slot) & main_vis[..., None],
            slot_is(main.last_target) & main_vis[..., None],
            slot_is(helper.held_slot),
            slot_is(helper.last_target),
            jnp.broadcast_to(slots < cat.MAX_FIXTURES, present.shape),
        ],
        -1,
    ).astype(f32)
    agents = lambda name: jnp.stack(  # noqa: E731
        [jnp.asarray(getattr(main, name)), jnp.asarray(getattr(helper, name))], axis=-1
    )
    yaw = agents("yaw").astype(f32)
    z = lambda x: jnp.where(fv.reshape(fv.shape + (1,) * (x.ndim - 2)), x, jnp.zeros_like(x))  # noqa: E731
    return Features(
        entity_type=z(jnp.asarray(window.entity_type, jnp.int32)),
        parent_type=z(jnp.asarray(window.parent_type, jnp.int32)),
        height=z(jnp.asarray(window.height, f32)[..., None]),
        mass=z(jnp.asarray(window.mass, f32)[..., None]),
        position=z(jnp.asarray(window.position, f32)),
        distance=z(distance),
        flags=z(flags),
        present=present,
        agent_held=z(agents("held_type").astype(jnp.int32)),
        agent_verb=z(agents("last_verb").astype(jnp.int32)),
        agent_success=z(agents("last_success").astype(f32)[..., None]),
        agent_position=z(jnp.moveaxis(agents("position"), -1, -2).astype(f32)),
        agent_rotation=z(jnp.stack([jnp.cos(yaw), jnp.sin(yaw)], -1)),
        agent_visible=z(agents("visible").astype(f32)[..., None]),
        step=z(jnp.asarray(window.step, f32)[..., None] / config.MAX_STEPS),
        frame_valid=fv,
    )


# --------------------------------------------------------------------------- modules


class MLP(nn.Module):
    """Dense -> GELU -> Dense."""

    hidden: int
    out: int

    @nn.compact
    def __call__(self, x):
        return nn.Dense(self.out)(nn.gelu(nn.Dense(self.hidden)(x)))


class Block(nn.Module):
    """Pre-LayerNorm transformer encoder block; `mask` bool [..., L] marks keys that may be seen."""

    heads: int
    mlp: int
    dropout: float

    @nn.compact
    def __call__(self, x, mask, train: bool):
        attn_mask = mask[..., None, None, :]  # [..., 1 (heads), 1 (queries), L (keys)]
        h = nn.LayerNorm()(x)
        h = nn.MultiHeadDotProductAttention(
            num_heads=self.heads, dropout_rate=self.dropout, deterministic=not train
        )(h, h, mask=attn_mask)
        x = x + nn.Dropout(self.dropout, deterministic=not train)(h)
        h = MLP(self.mlp, x.shape[-1])(nn.LayerNorm()(x))
        return x + nn.Dropout(self.dropout, deterministic=not train)(h)


class Transformer(nn.Module):
    layers: int
    heads: int
    mlp: int
    dropout: float

    @nn.compact
    def __call__(self, x, mask, train: bool):
        for _ in range(self.layers):
            x = Block(self.heads, self.mlp, self.dropout)(x, mask, train)
        return nn.LayerNorm()(x)


class ObjectEncoder(nn.Module):
    """Per-entity features: 7 properties x `embed` (type, parent, height, mass, position, distance,
    flags), concatenated (224) and projected to `width`."""

    cfg: OpponentConfig

    @nn.compact
    def __call__(self, f: Features):
        e = self.cfg.embed
        parts = [
            nn.Embed(cat.N_TYPES, e, name="type")(f.entity_type),
            nn.Embed(cat.N_TYPES, e, name="parent")(f.parent_type),
            MLP(e, e, name="height")(f.height),
            MLP(e, e, name="mass")(f.mass),
            MLP(e, e, name="position")(f.position),
            MLP(e, e, name="distance")(f.distance),
            MLP(e, e, name="flags")(f.flags),
        ]
        return nn.Dense(self.cfg.width)(nn.gelu(jnp.concatenate(parts, -1)))


class AgentEncoder(nn.Module):
    """One agent row: held type, last verb (+ success -> action feature), position, yaw, visible."""

    cfg: OpponentConfig

    @nn.compact
    def __call__(self, held, verb, success, position, rotation, visible):
        e = self.cfg.embed
        action = MLP(e, e, name="action")(
            jnp.concatenate([nn.Embed(len(T.VERBS), e, name="verb")(verb), success], -1)
        )
        parts = [
            nn.Embed(cat.N_TYPES, e, name="held")(held),
            action,
            MLP(e, e, name="position")(position),
            MLP(e, e, name="rotation")(rotation),
            visible,
        ]
        return MLP(self.cfg.agent, self.cfg.agent)(jnp.concatenate(parts, -1))


class OpponentModel(nn.Module):
    """Goal and capability inference from a window of helper observations (module docstring)."""

    cfg: OpponentConfig = OpponentConfig()

    def __call__(self, window: Observation, frame_valid, *, train: bool = False) -> OpponentOutput:
        return self.from_features(featurize(window, frame_valid), train=train)

    @nn.compact
    def from_features(self, f: Features, *, train: bool = False) -> OpponentOutput:
        cfg = self.cfg
        B, W, Nn = f.entity_type.shape
        fv = f.frame_valid

        # ---- per frame: object transformer over [object token, entities]
        ent = ObjectEncoder(cfg, name="object_encoder")(f)  # [B, W, N, width]
        token = self.param("object_token", nn.initializers.normal(0.02), (cfg.width,))
        tok = jnp.broadcast_to(token, (B, W, 1, cfg.width))
        x = jnp.concatenate([tok, ent], 2).reshape(B * W, Nn + 1, cfg.width)
        mask = jnp.concatenate([jnp.ones((B, W, 1), bool), f.present], 2).reshape(B * W, Nn + 1)
        x = Transformer(cfg.obj_layers, cfg.obj_heads, cfg.obj_mlp, cfg.obj_dropout,
                        name="object_transformer")(x, mask, train)  # fmt: skip
        x = x.reshape(B, W, Nn + 1, cfg.width)
        obj_feat, slot_tokens = x[:, :, 0], x[:, :, 1:]

        # ---- agents and the per-frame state feature
        enc = AgentEncoder(cfg, name="agent_encoder")
        ag = enc(
            f.agent_held,
            f.agent_verb,
            f.agent_success,
            f.agent_position,
            f.agent_rotation,
            f.agent_visible,
        )  # fmt: skip  [B, W, 2, agent]
        state = jnp.concatenate([obj_feat, ag.reshape(B, W, -1), f.step], -1)
        state = MLP(cfg.state, cfg.state, name="state_mlp")(state)  # [B, W, state]
        pad = self.param("pad_frame", nn.initializers.normal(0.02), (cfg.state,))
        state = jnp.where(fv[..., None], state, pad)

        # ---- window: time feature and the two temporal transformers
        time = MLP(cfg.state, cfg.state, name="window_mlp")(state.reshape(B, W * cfg.state))
        pos = self.param("frame_position", nn.initializers.normal(0.02), (W, cfg.state))
        seq = jnp.concatenate([time[:, None], state + pos], 1)  # [B, 1 + W, state]
        seq_mask = jnp.concatenate([jnp.ones((B, 1), bool), fv], 1)
        goal = Transformer(cfg.time_layers, cfg.time_heads, cfg.time_mlp, cfg.time_dropout,
                           name="goal_transformer")(seq, seq_mask, train)[:, 0]  # fmt: skip
        capf = Transformer(cfg.time_layers, cfg.time_heads, cfg.time_mlp, cfg.time_dropout,
                           name="capability_transformer")(seq, seq_mask, train)[:, 0]  # fmt: skip

        # ---- heads
        tg = jnp.concatenate([time, goal], -1)
        kind_logits = MLP(cfg.head, N_GOAL_KINDS, name="goal_kind_head")(tg)
        o1 = MLP(cfg.head, cfg.head, name="object_feature")(tg)
        o2 = MLP(cfg.head, cfg.head, name="receptacle_feature")(jnp.concatenate([tg, o1], -1))
        # Slot keys: the slot's transformer output at the last frame and its mean over valid frames.
        seen = f.present.astype(jnp.float32)[..., None]  # [B, W, N, 1]
        mean_tok = jnp.sum(slot_tokens * seen, 1) / jnp.maximum(jnp.sum(seen, 1), 1.0)
        keys_in = jnp.concatenate([slot_tokens[:, -1], mean_tok], -1)  # [B, N, 2 width]
        present_any = jnp.any(f.present, axis=1)  # [B, N]

        def pointer(q, name):
            k = nn.Dense(cfg.head, name=f"{name}_key")(nn.gelu(keys_in))
            qv = nn.Dense(cfg.head, name=f"{name}_query")(q)
            logits = jnp.einsum("bd,bnd->bn", qv, k) / jnp.sqrt(cfg.head)
            return jnp.where(present_any, logits, NEG)

        tc = jnp.concatenate([time, capf], -1)
        return OpponentOutput(
            goal_kind_logits=kind_logits,
            object_logits=pointer(o1, "object"),
            receptacle_logits=pointer(o2, "receptacle"),
            capability=nn.sigmoid(MLP(cfg.head, 6, name="capability_head")(tc)),
            capability_type_logits=MLP(cfg.head, N_CAPABILITY_TYPES, name="capability_type_head")(
                tc
            ),
            goal_feature=goal,
            capability_feature=capf,
        )


# --------------------------------------------------------------------------- inputs


def dummy_window(batch: int = 1, window: int = WINDOW) -> tuple[Observation, jnp.ndarray]:
    """An all-zero observation window [batch, window, ...] with every frame valid (for init)."""
    b = (batch, window)
    zi = lambda *s: jnp.zeros(b + s, jnp.int32)  # noqa: E731
    zb = lambda *s: jnp.zeros(b + s, bool)  # noqa: E731
    zf = lambda *s: jnp.zeros(b + s, jnp.float32)  # noqa: E731

    def agent():
        return AgentView(visible=zb(), position=zf(3), yaw=zf(), held_type=zi(), held_slot=zi() - 1,
                         last_verb=zi(), last_target=zi() - 1, last_success=zb())  # fmt: skip

    obs = Observation(
        present=zb(N_SLOTS), entity_type=zi(N_SLOTS), mass=zf(N_SLOTS), visible=zb(N_SLOTS),
        visible_to_main=zb(N_SLOTS), parent_type=zi(N_SLOTS), parent_slot=zi(N_SLOTS) - 1,
        is_picked_up=zb(N_SLOTS), is_open=zb(N_SLOTS), is_cooked=zb(N_SLOTS), is_on=zb(N_SLOTS),
        height=zf(N_SLOTS), position=zf(N_SLOTS, 3), distance=zf(N_SLOTS), helper=agent(),
        main=agent(), action_mask=zb(T.N_ACTIONS), step=zi(),
    )  # fmt: skip
    return obs, jnp.ones(b, bool)


def observation_from_batch(batch: dict[str, np.ndarray]) -> tuple[Observation, np.ndarray]:
    """`models.dataset.Dataset.batch()` dict -> (Observation window [B, W, ...], frame_valid).

    The dataset stores agent rows stacked on an axis of 2 (0 = main, 1 = helper) and no action
    mask (the model does not read it: zeros)."""
    a = lambda name, i: np.asarray(batch[f"agent_{name}"][..., i])  # noqa: E731

    def agent(i: int) -> AgentView:
        return AgentView(
            visible=a("visible", i).astype(bool),
            position=np.asarray(batch["agent_position"][..., i, :], np.float32),
            yaw=a("yaw", i).astype(np.float32),
            held_type=a("held_type", i).astype(np.int32),
            held_slot=a("held_slot", i).astype(np.int32),
            last_verb=a("last_verb", i).astype(np.int32),
            last_target=a("last_target", i).astype(np.int32),
            last_success=a("last_success", i).astype(bool),
        )

    i32 = lambda k: np.asarray(batch[k], np.int32)  # noqa: E731
    f32 = lambda k: np.asarray(batch[k], np.float32)  # noqa: E731
    b = lambda k: np.asarray(batch[k], bool)  # noqa: E731
    pos = f32("position")
    obs = Observation(
        present=b("present"), entity_type=i32("entity_type"), mass=f32("mass"),
        visible=b("visible"), visible_to_main=b("visible_to_main"),
        parent_type=i32("parent_type"), parent_slot=i32("parent_slot"),
        is_picked_up=b("is_picked_up"), is_open=b("is_open"), is_cooked=b("is_cooked"),
        is_on=b("is_on"), height=pos[..., 2], position=pos, distance=f32("distance"),
        helper=agent(1), main=agent(0),
        action_mask=np.zeros(pos.shape[:-2] + (0,), bool),  # unused by the model
        step=i32("step"),
    )  # fmt: skip
    return obs, np.asarray(batch["frame_valid"], bool)


def init_params(model: OpponentModel, seed: int = 0) -> Any:
    """Fresh parameters for `model`."""
    obs, fv = dummy_window(1, model.cfg.window)
    return model.init(jax.random.key(seed), obs, fv)["params"]


def count_params(params: Any) -> int:
    return int(sum(np.prod(x.shape) for x in jax.tree_util.tree_leaves(params)))


# --------------------------------------------------------------------------- checkpoints


def save_opponent(
    path: str | Path, cfg: OpponentConfig, params: Any, meta: dict | None = None
) -> Path:
    """Write an inference checkpoint (msgpack via flax.serialization): the config, metadata and the
    parameters stored as float16 (halves the file; the accuracy change is below 1e-3)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    half = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float16), params)
    blob = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "config": json.dumps(dataclasses.asdict(cfg), sort_keys=True),
        "meta": json.dumps(meta or {}, sort_keys=True),
        "params": serialization.to_state_dict(half),
    }
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_bytes(serialization.msgpack_serialize(blob))
    tmp.replace(path)
    return path


def read_checkpoint(path: str | Path | None = None) -> tuple[OpponentConfig, Any, dict]:
    """(config, float32 params, metadata) of an inference checkpoint; a missing or corrupt file is a
    one-line ValueError naming the path and how to retrain."""
    path = Path(path) if path is not None else DEFAULT_CHECKPOINT
    if not path.is_file():
        raise ValueError(f"opponent model checkpoint {path} not found; {_RETRAIN}")
    try:
        blob = serialization.msgpack_restore(path.read_bytes())
        if not isinstance(blob, dict) or blob.get("format") != CHECKPOINT_FORMAT:
            raise ValueError("not an opponent model checkpoint")
        if blob.get("version") != CHECKPOINT_VERSION:
            raise ValueError(
                f"checkpoint version {blob.get('version')}, expected {CHECKPOINT_VERSION}"
            )
        cfg = OpponentConfig.from_dict(json.loads(blob["config"]))
        meta = json.loads(blob.get("meta", "{}"))
        template = jax.eval_shape(lambda: init_params(OpponentModel(cfg)))
        raw = blob["params"]
        params = serialization.from_state_dict(template, raw)
        shapes_ok = jax.tree_util.tree_all(
            jax.tree_util.tree_map(
                lambda t, p: tuple(t.shape) == tuple(np.shape(p)), template, params
            )
        )
        if not shapes_ok:
            raise ValueError("parameter shapes do not match the model config")
        params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), params)
    except ValueError as e:
        raise ValueError(
            f"opponent model checkpoint {path} is unreadable ({e}); {_RETRAIN}"
        ) from None
    except Exception as e:  # msgpack/flax errors of a truncated or foreign file
        raise ValueError(
            f"opponent model checkpoint {path} is corrupt ({type(e).__name__}); {_RETRAIN}"
        ) from None
    return cfg, params, meta


def load_opponent(path: str | Path | None = None) -> tuple[OpponentModel, Any]:
    """(model, params) from a checkpoint; None = the committed default `opponent_v1.msgpack`."""
    cfg, params, _ = read_checkpoint(path)
    return OpponentModel(cfg), params
