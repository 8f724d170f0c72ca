"""The rules of the Smart Help world as pure JAX functions (SPEC 3-5).

Everything here works on one episode (unbatched) with static shapes; `vmap` batches it. No Python
branching on traced values. The two agents are indexed 0 = main, 1 = helper; holders and credits use
`types.MAIN` (1) and `types.HELPER` (2), i.e. agent index + 1.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from benchmark import catalogue as cat
from benchmark import config
from benchmark.world import types as T
from benchmark.world.bank import KitchenBank
from benchmark.world.state import EpisodeArrays, World

N, F, S, G = cat.N_SLOTS, cat.MAX_FIXTURES, cat.MAX_SPOTS, config.MAX_GOALS
HAND_HEIGHT = 1.0  # z of a carried object (m)

# Per-type tables (indexed by type id).
_PICKUPABLE = jnp.asarray(cat.IS_PICKUPABLE)
_RECEPTACLE = jnp.asarray(cat.IS_RECEPTACLE)
_OPENABLE = jnp.asarray(cat.IS_OPENABLE)
_TOGGLEABLE = jnp.asarray(cat.IS_TOGGLEABLE)
_COOKABLE = jnp.asarray(cat.IS_COOKABLE)
_MASS = jnp.asarray(cat.MASS_TABLE)
_MICROWAVE = cat.TYPE_ID["Microwave"]
_HEATERS = np.zeros(cat.N_TYPES, bool)
_HEATERS[[cat.TYPE_ID["Microwave"], cat.TYPE_ID["Toaster"]]] = True
_HEATERS = jnp.asarray(_HEATERS)
_COOKWARE = np.zeros(cat.N_TYPES, bool)
_COOKWARE[[cat.TYPE_ID["Pan"], cat.TYPE_ID["Pot"]]] = True
_COOKWARE = jnp.asarray(_COOKWARE)
_BURNER = cat.TYPE_ID["StoveBurner"]


def _object_spot_tables() -> tuple[np.ndarray, np.ndarray]:
    off = np.zeros((cat.N_TYPES, S, 3), np.float32)
    count = np.zeros(cat.N_TYPES, np.int32)
    for name, offsets in cat.OBJECT_SPOT_OFFSETS.items():
        tid = cat.TYPE_ID[name]
        off[tid, : len(offsets)] = offsets
        count[tid] = len(offsets)
    return off, count


_OBJ_SPOT_OFF, _OBJ_N_SPOTS = (jnp.asarray(a) for a in _object_spot_tables())


def onehot_set(x: jnp.ndarray, i: jnp.ndarray, value: jnp.ndarray, when: jnp.ndarray = True):
    """x with x[i] = value where `when` (an elementwise select: far cheaper than a scatter under
    vmap on CPU)."""
    return jnp.where((jnp.arange(x.shape[0]) == i) & when, value, x)


class Locate:
    """Where entities are: position, root fixture/spot or holder, enclosure, for slot index `e`
    (a scalar for one entity, `arange(N)` for all)."""

    def __init__(self, bank: KitchenBank, ep: EpisodeArrays, w: World, e: jnp.ndarray):
        row, etype = ep.row, ep.entity_type
        p1 = w.parent[e]
        has_p1 = p1 >= 0
        p1c = jnp.maximum(p1, 0)
        p1_obj = has_p1 & (p1 >= F)
        sp = jnp.maximum(w.spot[e], 0)
        holder = w.holder[e]
        # The parent's own place, used when the parent is an object (it rests on a fixture spot or
        # in a hand: receptacle objects never nest).
        q = w.parent[p1c]
        q_holder = w.holder[p1c]
        hands = jnp.concatenate(
            [bank.cell_xy[row, w.agent_cell], jnp.full((2, 1), HAND_HEIGHT, jnp.float32)], axis=1
        )
        spot_of = lambda f, k: bank.spot_pos[row, jnp.clip(f, 0, F - 1), jnp.maximum(k, 0)]  # noqa: E731
        hand_of = lambda h: hands[jnp.clip(h - 1, 0, 1)]  # noqa: E731
        at = lambda c: c[..., None] if jnp.ndim(c) else c  # noqa: E731
        parent_pos = jnp.where(at(q_holder > 0), hand_of(q_holder), spot_of(q, w.spot[p1c]))
        nested = parent_pos + _OBJ_SPOT_OFF[etype[p1c], sp]
        obj_pos = jnp.where(
            at(holder > 0), hand_of(holder), jnp.where(at(p1_obj), nested, spot_of(p1c, sp))
        )
        fixture_pos = bank.fixture_pos[row, jnp.clip(e, 0, F - 1)]
        self.pos = jnp.where(at(e < F), fixture_pos, obj_pos)
        self.root_fixture = jnp.where(p1_obj, q, jnp.where(has_p1, p1, -1))
        self.root_spot = jnp.where(p1_obj, w.spot[p1c], w.spot[e])
        self.root_holder = jnp.where(p1_obj, q_holder, holder)
        closed = lambda x: _OPENABLE[etype[x]] & ~w.is_open[x]  # noqa: E731
        self.enclosed = (has_p1 & closed(p1c)) | (p1_obj & (q >= 0) & closed(jnp.maximum(q, 0)))


# Affordances of each type as bits, so one gather answers every question about a type.
_PICK_BIT, _RECEPTACLE_BIT, _OPEN_BIT, _TOGGLE_BIT, _OBJ_RECEPTACLE_BIT = 1, 2, 4, 8, 16
_TYPE_BITS = jnp.asarray(
    cat.IS_PICKUPABLE * _PICK_BIT
    + cat.IS_RECEPTACLE * _RECEPTACLE_BIT
    + cat.IS_OPENABLE * _OPEN_BIT
    + cat.IS_TOGGLEABLE * _TOGGLE_BIT
    + cat.IS_OBJECT_RECEPTACLE * _OBJ_RECEPTACLE_BIT,
    jnp.int32,
)


def _has(bits: jnp.ndarray, bit: int) -> jnp.ndarray:
    return (bits & bit) > 0


class TargetView:
    """`Locate` for one target slot, plus its own state, with few gathers: the per-slot integer
    state is stacked so that one gather reads a whole row (under vmap on CPU every gather costs a
    pass over the batch; this view needs five)."""

    def __init__(self, bank: KitchenBank, ep: EpisodeArrays, w: World, t: jnp.ndarray, hand):
        row = ep.row
        rows = jnp.stack(
            [ep.entity_type, w.parent, w.spot, w.holder, w.is_open.astype(jnp.int32),
             w.is_on.astype(jnp.int32)],
            axis=1,
        )  # fmt: skip
        r_t = rows[t]
        self.type, p1, sp, self.holder = r_t[0], r_t[1], r_t[2], r_t[3]
        self.is_open, self.is_on = r_t[4] > 0, r_t[5] > 0
        has_p1 = p1 >= 0
        p1_obj = has_p1 & (p1 >= F)
        r_p = rows[jnp.maximum(p1, 0)]
        q, p1_spot, q_holder, p1_open = r_p[1], r_p[2], r_p[3], r_p[4] > 0
        r_q = rows[jnp.maximum(q, 0)]
        types = jnp.stack([self.type, r_p[0], r_q[0], ep.entity_type[jnp.maximum(hand, 0)]])
        bits = _TYPE_BITS[types]
        self.bits, self.hand_bits = bits[0], bits[3]
        # Position: a fixture's centre; a held object in the hand; else its (root) spot, plus the
        # offset on the plate/pan it rests on.
        holder_any = jnp.where(self.holder > 0, self.holder, jnp.where(p1_obj, q_holder, 0))
        hand_xy = bank.cell_xy[row, w.agent_cell[jnp.clip(holder_any - 1, 0, 1)]]
        hand_pos = jnp.concatenate([hand_xy, jnp.full((1,), HAND_HEIGHT, jnp.float32)])
        f_idx = jnp.where(p1_obj, q, p1)
        k_idx = jnp.where(p1_obj, p1_spot, sp)
        base = bank.spot_pos[row, jnp.clip(f_idx, 0, F - 1), jnp.maximum(k_idx, 0)]
        offset = jnp.where(p1_obj, _OBJ_SPOT_OFF[r_p[0], jnp.maximum(sp, 0)], 0.0)
        nested_in_hand = (self.holder == 0) & (holder_any > 0)
        obj_pos = jnp.where(
            holder_any > 0, hand_pos + jnp.where(nested_in_hand, offset, 0.0), base + offset
        )
        fixture_pos = bank.fixture_pos[row, jnp.minimum(t, F - 1)]
        self.pos = jnp.where(t < F, fixture_pos, obj_pos)
        self.root_fixture = jnp.where(p1_obj, q, jnp.where(has_p1, p1, -1))
        self.root_holder = jnp.where(p1_obj, q_holder, self.holder)
        closed_p1 = _has(bits[1], _OPEN_BIT) & ~p1_open
        closed_q = _has(bits[2], _OPEN_BIT) & (r_q[4] == 0)
        self.enclosed = (has_p1 & closed_p1) | (p1_obj & (q >= 0) & closed_q)


def lift_mass(ep: EpisodeArrays, w: World, t: jnp.ndarray) -> jnp.ndarray:
    """Mass lifted when picking t up: itself plus what rests in/on it."""
    masses = _MASS[ep.entity_type]
    return masses[t] + jnp.sum(jnp.where(w.parent == t, masses, 0.0))


def free_spot(
    bank: KitchenBank, ep: EpisodeArrays, w: World, r: jnp.ndarray, r_z, rtype
) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    """(first free spot index of receptacle r, whether one exists, its height); r_z, rtype = z and
    type of r."""
    n_spots = jnp.where(r < F, bank.n_spots[ep.row, jnp.minimum(r, F - 1)], _OBJ_N_SPOTS[rtype])
    ks = jnp.arange(S)
    occupied = jnp.any((w.parent == r)[:, None] & (w.spot[:, None] == ks[None, :]), axis=0)
    free = ~occupied & (ks < n_spots)
    k = jnp.argmax(free)
    fixture_z = bank.spot_pos[ep.row, jnp.minimum(r, F - 1), k, 2]
    height = jnp.where(r < F, fixture_z, r_z + _OBJ_SPOT_OFF[rtype, k, 2])
    return k, jnp.any(free), height


def interaction_cell(bank: KitchenBank, ep: EpisodeArrays, w: World, loc: Locate, t, agent: int):
    """Cell an agent walks to in order to act on slot t (loc = Locate of t)."""
    other = 1 - agent
    fixture = jnp.where(t < F, t, loc.root_fixture)
    cell = bank.interaction_cell[ep.row, jnp.clip(fixture, 0, F - 1)]
    cell = jnp.where(loc.root_holder == other + 1, w.agent_cell[other], cell)
    return jnp.where(loc.root_holder == agent + 1, w.agent_cell[agent], cell)


def _yaw_to(src_xy: jnp.ndarray, dst_xy: jnp.ndarray, default: jnp.ndarray) -> jnp.ndarray:
    d = dst_xy - src_xy
    far = jnp.sum(d * d) > 1e-8
    return jnp.where(far, jnp.arctan2(d[1], d[0]), default)


def decode(action) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    """(in table, verb, target slot) of an action index (an out-of-table action decodes as Wait)."""
    action = jnp.asarray(action, jnp.int32)
    in_table = (action >= 0) & (action < T.N_ACTIONS)
    a = jnp.where(in_table, action, 0)
    return in_table, jnp.where(a == 0, T.WAIT, 1 + (a - 1) // N), jnp.where(a == 0, 0, (a - 1) % N)


def apply_action(
    bank: KitchenBank,
    ep: EpisodeArrays,
    w: World,
    agent: int,
    action: jnp.ndarray,
    capability: jnp.ndarray,
    forbidden: jnp.ndarray,
) -> tuple[World, jnp.ndarray, jnp.ndarray]:
    """One agent's intentional action. Returns (world, success, object moved by it or -1).

    `forbidden` is a slot this agent may not pick up this step (the object the main agent just acted
    on: conflicts go to the main agent), -1 for none. Out-of-table actions are failed no-ops.
    """
    other = 1 - agent
    action = jnp.asarray(action, jnp.int32)
    in_table, verb, t = decode(action)
    hand = w.held[agent]
    loc = TargetView(bank, ep, w, t, hand)
    ttype, bits = loc.type, loc.bits
    present = ttype != 0
    reach = capability[0] + config.REACH_OFFSET
    able = capability[2:] >= config.ABILITY_THRESHOLD  # open, close, on, off
    empty_hand = hand < 0
    t_open, t_on = loc.is_open, loc.is_on

    # PickUp: hand empty, pickupable, not behind a closed door, capability; hand-over from the other.
    from_other = loc.holder == other + 1
    lift_ok = lift_mass(ep, w, t) <= capability[1]
    free_pick = (loc.root_holder == T.NOBODY) & lift_ok & (loc.pos[2] <= reach)
    pick_ok = (
        (verb == T.PICKUP) & present & _has(bits, _PICK_BIT) & empty_hand & ~loc.enclosed
        & (t != forbidden) & jnp.where(from_other, lift_ok, free_pick)
    )  # fmt: skip
    # Put: holding something; an open (if openable), free, reachable receptacle not in a hand.
    k_free, has_free, spot_z = free_spot(bank, ep, w, t, loc.pos[2], ttype)
    nests = (t >= F) & _has(loc.hand_bits, _OBJ_RECEPTACLE_BIT)  # no receptacle in a receptacle
    openable = _has(bits, _OPEN_BIT)
    put_ok = (
        (verb == T.PUT) & present & ~empty_hand & _has(bits, _RECEPTACLE_BIT) & (t != hand)
        & (loc.root_holder == T.NOBODY) & ~loc.enclosed & (~openable | t_open)
        & ~nests & has_free & (spot_z <= reach)
    )  # fmt: skip
    microwave = ttype == _MICROWAVE
    toggleable = _has(bits, _TOGGLE_BIT)
    open_ok = (verb == T.OPEN) & openable & ~t_open & able[0] & ~(microwave & t_on)  # interlock
    close_ok = (verb == T.CLOSE) & openable & t_open & able[1]
    on_ok = (verb == T.TOGGLE_ON) & toggleable & ~t_on & able[2] & ~(microwave & t_open)
    off_ok = (verb == T.TOGGLE_OFF) & toggleable & t_on & able[3]
    success = jnp.where(
        verb == T.WAIT, in_table, (pick_ok | put_ok | open_ok | close_ok | on_ok | off_ok) & present
    )

    # Effects.
    me = agent + 1
    moved = pick_ok | put_ok
    moved_obj = jnp.where(pick_ok, t, jnp.where(put_ok, hand, -1))
    parent = onehot_set(w.parent, moved_obj, jnp.where(pick_ok, -1, t), moved)
    spot = onehot_set(w.spot, moved_obj, jnp.where(pick_ok, -1, k_free), moved)
    holder = onehot_set(w.holder, moved_obj, jnp.where(pick_ok, me, 0), moved)
    held = w.held.at[agent].set(jnp.where(pick_ok, t, jnp.where(put_ok, -1, hand)))
    held = held.at[other].set(jnp.where(pick_ok & from_other, -1, held[other]))
    is_open = onehot_set(w.is_open, t, open_ok, open_ok | close_ok)
    is_on = onehot_set(w.is_on, t, on_ok, on_ok | off_ok)

    # Navigation: walk to the target's interaction cell (if the slot holds an entity), face it.
    moves = (verb != T.WAIT) & present
    cur = w.agent_cell[agent]
    dest = jnp.where(moves, interaction_cell(bank, ep, w, loc, t, agent), cur)
    path = bank.cell_dist[ep.row, cur, dest].astype(jnp.int32)
    dest_xy = bank.cell_xy[ep.row, dest]
    look_at = jnp.where(moves, loc.pos[:2], bank.cell_xy[ep.row, w.agent_cell[other]])
    yaw = _yaw_to(dest_xy, look_at, w.agent_yaw[agent])

    w = w.replace(
        parent=parent, spot=spot, holder=holder, held=held, is_open=is_open, is_on=is_on,
        agent_cell=w.agent_cell.at[agent].set(dest), agent_yaw=w.agent_yaw.at[agent].set(yaw),
        last_action=w.last_action.at[agent].set(action),
        last_success=w.last_success.at[agent].set(success),
        last_path=w.last_path.at[agent].set(path),
    )  # fmt: skip
    return cook(ep, w), success, jnp.where(success, moved_obj, -1)


def cook(ep: EpisodeArrays, w: World) -> World:
    """Cookable objects in a switched-on microwave/toaster, or in a pan/pot on a lit burner."""
    etype = ep.entity_type
    p1 = jnp.maximum(w.parent, 0)
    has_p1 = w.parent >= 0
    in_heater = has_p1 & _HEATERS[etype[p1]] & w.is_on[p1]
    p2 = jnp.maximum(w.parent[p1], 0)
    on_burner = (
        has_p1 & _COOKWARE[etype[p1]] & (w.parent[p1] >= 0) & (etype[p2] == _BURNER) & w.is_on[p2]
    )
    return w.replace(is_cooked=w.is_cooked | (_COOKABLE[etype] & (in_heater | on_burner)))


# --------------------------------------------------------------------------- goals and progress


def goal_conditions(ep: EpisodeArrays, w: World) -> jnp.ndarray:
    """bool [G]: whether each goal's condition holds now (False for padding goals)."""
    kind, obj, rec = ep.goals[:, 0], jnp.maximum(ep.goals[:, 1], 0), ep.goals[:, 2]
    held = w.holder[obj] > 0
    inside = w.parent[obj] == rec
    cond = jnp.select(
        [kind == T.G_GET, (kind == T.G_IN) | (kind == T.G_ON), kind == T.G_KEEP_OPEN,
         kind == T.G_KEEP_CLOSE, kind == T.G_KEEP_ON, kind == T.G_KEEP_OFF],
        [held, inside, w.is_open[obj], ~w.is_open[obj], w.is_on[obj], ~w.is_on[obj]],
        False,
    )  # fmt: skip
    return cond & (jnp.arange(G) < ep.n_goals)


def in_force_table(goals: jnp.ndarray, n_goals: jnp.ndarray) -> jnp.ndarray:
    """in_force_at[j, p]: with the pointer at p, keep goal j (< p) is in force iff no achieved later
    goal (j < g < p) is about the same entity (as its object or its receptacle)."""
    kind, obj, rec = goals[:, 0], goals[:, 1], goals[:, 2]
    idx = jnp.arange(G)
    is_keep = (kind >= T.G_KEEP_OPEN) & (kind <= T.G_KEEP_OFF) & (idx < n_goals)
    about = (obj[None, :] == obj[:, None]) | (rec[None, :] == obj[:, None])  # [j, g]
    releases = about & (idx[None, :] > idx[:, None]) & (idx[None, :] < n_goals)
    p = jnp.arange(G + 1)
    released = jnp.cumsum(releases, axis=1)  # [j, g]: releases by goals <= g
    released_before = jnp.concatenate([jnp.zeros((G, 1), released.dtype), released], axis=1)
    return is_keep[:, None] & (idx[:, None] < p[None, :]) & (released_before == 0)


def update_progress(
    ep: EpisodeArrays,
    w: World,
    cond_before: jnp.ndarray,
    agent_id: int,
    lambda_e: float,
) -> tuple[World, jnp.ndarray, jnp.ndarray]:
    """Progress after one agent's sub-action: credit, fall-back, advance, reward.

    Returns (world, helper reward from goals passed, number of goals newly paid to the helper).
    """
    cond = goal_conditions(ep, w)
    maker = jnp.where(cond & ~cond_before, agent_id, w.maker)
    # Advance past every leading goal that holds ...
    idx = jnp.arange(G)
    ok = (cond | (idx < w.pointer)) & (idx < ep.n_goals)
    advanced = jnp.sum(jnp.cumprod(ok.astype(jnp.int32)))
    # ... then fall back to the largest pointer at which every in-force keep goal holds. (Advancing
    # first lets the goal just achieved release the keep goal it supersedes, e.g. KeepOff after
    # KeepOn.) The goal fallen back to is a broken keep goal, so no second advance is needed.
    valid = ~jnp.any(ep.in_force_at & ~cond[:, None], axis=0)  # [G + 1]
    p_idx = jnp.arange(G + 1)
    new_pointer = jnp.max(jnp.where(valid & (p_idx <= advanced), p_idx, 0))
    passed = (idx >= w.pointer) & (idx < new_pointer)
    credit = jnp.where(passed, maker, w.credit)
    pay = passed & (credit == T.HELPER) & ~w.paid
    per_goal = config.REWARD_GOAL + lambda_e * config.REWARD_UNNECESSARY * (~ep.necessary)
    reward = jnp.sum(jnp.where(pay, per_goal, 0.0))
    w = w.replace(maker=maker, credit=credit, paid=w.paid | pay, pointer=new_pointer)
    return w, reward, jnp.sum(pay)


def task_done(ep: EpisodeArrays, w: World) -> jnp.ndarray:
    cooked = (ep.cook_target < 0) | w.is_cooked[jnp.maximum(ep.cook_target, 0)]
    return (w.pointer >= ep.n_goals) & cooked


# --------------------------------------------------------------------------- main agent


def expert_action(bank: KitchenBank, ep: EpisodeArrays, w: World) -> jnp.ndarray:
    """The main agent's expert policy (full information), SPEC 6."""
    has_goal = w.pointer < ep.n_goals
    kind, x, r = ep.goals[jnp.minimum(w.pointer, G - 1)]
    xc = jnp.maximum(x, 0)
    hand = w.held[0]
    helper_has_x = w.holder[xc] == T.HELPER
    reach = ep.capability[0] + config.REACH_OFFSET
    # Nearest counter with a free spot the main agent can reach (to put down what it holds).
    # Spots fill first-free, so a counter has a free spot iff it holds fewer objects than spots.
    row = ep.row
    cs = bank.counter_slots[row]  # [MAX_COUNTERS], -1 padded
    csc = jnp.maximum(cs, 0)
    valid = cs >= 0
    load = jnp.sum(w.parent[None, :] == cs[:, None], axis=1)
    reachable = bank.spot_pos[row, csc, 0, 2] <= reach  # a counter's spots share one height
    usable = valid & (load < bank.n_spots[row, csc]) & reachable
    dist = bank.cell_dist[row, w.agent_cell[0], bank.interaction_cell[row, csc]].astype(jnp.int32)
    pick = jnp.where(
        jnp.any(usable),
        jnp.argmin(jnp.where(usable, dist, 10_000)),
        jnp.argmin(jnp.where(valid, dist, 10_000)),
    )
    counter = csc[pick]
    put_down = T.action_index(T.PUT) + counter
    carry_kind = (kind == T.G_GET) | (kind == T.G_IN) | (kind == T.G_ON)
    carry = jnp.where(
        hand == x,
        jnp.where(kind == T.G_GET, 0, T.action_index(T.PUT) + r),
        jnp.where(
            helper_has_x,
            0,
            jnp.where(hand >= 0, put_down, T.action_index(T.PICKUP) + xc),
        ),
    )
    keep_verb = jnp.select(
        [kind == T.G_KEEP_OPEN, kind == T.G_KEEP_CLOSE, kind == T.G_KEEP_ON],
        [T.OPEN, T.CLOSE, T.TOGGLE_ON],
        T.TOGGLE_OFF,
    )
    keep = 1 + (keep_verb - 1) * N + xc
    action = jnp.where(carry_kind, carry, keep)
    return jnp.where(has_goal, action, 0).astype(jnp.int32)
