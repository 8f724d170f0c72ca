"""Rule tests of the world kernel on the hand-made toy kitchen (exact heights, everything in sight)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from toy_kitchen import toy_kitchen

from benchmark import catalogue as cat
from benchmark import config
from benchmark.world import rules
from benchmark.world import types as T
from benchmark.world.env import SmartHelpEnv
from benchmark.world.episodes import G, goal_necessity, make_episode

K = toy_kitchen()
ENV = SmartHelpEnv([K])
FULL = np.ones(6, np.float32)
slot = {name: i for i, name in enumerate(K.entity_name) if name}
FRIDGE, MW, CM, COUNTER = (
    slot["Fridge_0"],
    slot["Microwave_0"],
    slot["CoffeeMachine_0"],
    slot["CounterTop_0"],
)
LOW_CAB, HIGH_CAB, DRAWER, TABLE = (
    slot["Cabinet_0"],
    slot["Cabinet_1"],
    slot["Drawer_0"],
    slot["DiningTable_0"],
)
SINK = slot["Sink_0"]
POTATO, MUG, FORK, CUP, PLATE, APPLE = (
    slot[f"{n}_0"] for n in ("Potato", "Mug", "Fork", "Cup", "Plate", "Apple")
)


def episode(placement=None, goals=(), capability=FULL, on=(), opened=(), cells=(0, 1), **kw):
    """An episode in the toy kitchen with a chosen placement {object: (fixture, spot)} and goals."""
    ep = make_episode(K, "ArrangeRoom", np.asarray(capability, np.float32), seed=0)
    parent, spot = ep.init_parent.copy(), ep.init_spot.copy()
    for obj, (f, k) in (placement or {}).items():
        clash = np.flatnonzero((parent == f) & (spot == k))
        for other in clash:  # move whatever sat there to a free spot of a worktop
            free = [
                (r, j) for r in (COUNTER, TABLE, SINK) for j in range(K.n_spots[r])
                if not ((parent == r) & (spot == j)).any() and (r, j) not in (placement or {}).values()
            ]  # fmt: skip
            parent[other], spot[other] = free[0]
        parent[obj], spot[obj] = f, k
    goal_arr = np.full((G, 3), -1, np.int32)
    goal_arr[: len(goals)] = np.asarray(goals, np.int32).reshape(-1, 3) if goals else 0
    is_on = np.zeros(cat.N_SLOTS, bool)
    is_on[list(on)] = True
    is_open = np.zeros(cat.N_SLOTS, bool)
    is_open[list(opened)] = True
    cap = np.asarray(capability, np.float32)
    return dataclasses.replace(
        ep, init_parent=parent, init_spot=spot, init_on=is_on, init_open=is_open,
        goals=goal_arr, n_goals=len(goals), capability=cap, cook_target=kw.get("cook", -1),
        necessary=goal_necessity(K, list(map(tuple, goals)), parent, spot, cap),
        agent_cell=np.asarray(cells, np.int32),
    )  # fmt: skip


def act(ep, world, agent, verb, target=0, capability=None):
    arrays = ENV.episode(ep)
    cap = jnp.asarray(capability if capability is not None else ep.capability, jnp.float32)
    w, ok, _ = rules.apply_action(
        ENV.bank, arrays, world, agent, T.action_index(verb, target), cap, -1
    )
    return w, bool(ok)


def world_of(ep):
    return ENV.reset(jax.random.key(0), ep).world


# --------------------------------------------------------------------------- capability thresholds


@settings(max_examples=40, deadline=None)
@given(beta=st.floats(0.0, 1.0), obj=st.sampled_from([POTATO, FORK, CUP, MUG, APPLE]))
def test_pickup_weight_threshold(beta, obj):
    ep = episode({obj: (TABLE, 0)}, capability=[1, beta, 1, 1, 1, 1])
    _, ok = act(ep, world_of(ep), 0, T.PICKUP, obj)
    assert ok == (cat.MASS_TABLE[K.entity_type[obj]] <= np.float32(beta))


@settings(max_examples=40, deadline=None)
@given(
    alpha=st.floats(0.0, 1.0),
    where=st.sampled_from([(LOW_CAB, 0), (DRAWER, 0), (COUNTER, 0), (FRIDGE, 6)]),
)
def test_pickup_reach_threshold(alpha, where):
    ep = episode({FORK: where}, capability=[alpha, 1, 1, 1, 1, 1], opened=(LOW_CAB, DRAWER, FRIDGE))
    _, ok = act(ep, world_of(ep), 0, T.PICKUP, FORK)
    z = K.spot_pos[where[0], where[1], 2]
    assert ok == bool(z <= np.float32(alpha) + np.float32(0.5))


@pytest.mark.parametrize("alpha, ok", [(0.45, True), (0.44, False)])
def test_put_needs_reach_to_the_spot(alpha, ok):
    # The microwave spot is at 0.95 m: reach alpha + 0.5 must cover it.
    ep = episode({FORK: (LOW_CAB, 0)}, capability=[alpha, 1, 1, 1, 1, 1], opened=(LOW_CAB, MW))
    w, picked = act(ep, world_of(ep), 0, T.PICKUP, FORK)
    assert picked
    assert act(ep, w, 0, T.PUT, MW)[1] == ok


@pytest.mark.parametrize("dim, verb, opened, on", [
    (2, T.OPEN, (), ()), (3, T.CLOSE, (FRIDGE,), ()), (4, T.TOGGLE_ON, (), ()), (5, T.TOGGLE_OFF, (), (CM,)),
])  # fmt: skip
@pytest.mark.parametrize("level, ok", [(0.5, True), (0.49, False), (0.0, False), (1.0, True)])
def test_ability_thresholds(dim, verb, opened, on, level, ok):
    cap = np.ones(6, np.float32)
    cap[dim] = level
    ep = episode(capability=cap, opened=opened, on=on)
    target = FRIDGE if verb in (T.OPEN, T.CLOSE) else CM
    assert act(ep, world_of(ep), 0, verb, target)[1] == ok


def test_microwave_interlock():
    ep = episode(on=(MW,))
    w = world_of(ep)
    assert not act(ep, w, 1, T.OPEN, MW)[1]  # on: the door stays shut
    w, ok = act(ep, w, 1, T.TOGGLE_OFF, MW)
    assert ok
    w, ok = act(ep, w, 1, T.OPEN, MW)
    assert ok
    assert not act(ep, w, 1, T.TOGGLE_ON, MW)[1]  # open: it will not start


def test_invalid_actions_change_nothing():
    ep = episode({FORK: (TABLE, 0)})
    w = world_of(ep)
    for verb, target in [(T.OPEN, FORK), (T.PUT, TABLE), (T.TOGGLE_ON, FRIDGE), (T.PICKUP, FRIDGE),
                         (T.PICKUP, cat.N_SLOTS - 1), (T.CLOSE, FRIDGE)]:  # fmt: skip
        w2, ok = act(ep, w, 1, verb, target)
        assert not ok
        for name in ("parent", "spot", "holder", "is_open", "is_on", "held"):
            np.testing.assert_array_equal(getattr(w2, name), getattr(w, name))
        assert not bool(w2.last_success[1])


def test_closed_receptacle_blocks_pickup_and_put():
    ep = episode({FORK: (FRIDGE, 0), APPLE: (TABLE, 1)})
    w = world_of(ep)
    assert not act(ep, w, 1, T.PICKUP, FORK)[1]
    w, _ = act(ep, w, 1, T.PICKUP, APPLE)
    assert not act(ep, w, 1, T.PUT, FRIDGE)[1]
    w, _ = act(ep, w, 1, T.OPEN, FRIDGE)
    w, ok = act(ep, w, 1, T.PUT, FRIDGE)
    assert ok and int(w.parent[APPLE]) == FRIDGE


def test_hand_over_needs_only_weight():
    # The main agent (reach 0.7 m) holds a fork; the helper takes it; a weak helper could not take a
    # heavy cup, while reach does not matter for a hand-over.
    ep = episode(
        {FORK: (LOW_CAB, 0), CUP: (LOW_CAB, 1)}, capability=[0.2, 1, 1, 1, 1, 1], opened=(LOW_CAB,)
    )
    w, ok = act(ep, world_of(ep), 0, T.PICKUP, FORK)
    assert ok
    w2, ok = act(ep, w, 1, T.PICKUP, FORK, capability=[0.0, 2, 1, 1, 1, 1])
    assert (
        ok
        and int(w2.held[1]) == FORK
        and int(w2.held[0]) == -1
        and int(w2.holder[FORK]) == T.HELPER
    )
    w3, _ = act(ep, world_of(ep), 0, T.PICKUP, CUP)
    assert not act(ep, w3, 1, T.PICKUP, CUP, capability=[2, 0.5, 1, 1, 1, 1])[1]


def test_cooking_in_microwave():
    ep = episode({POTATO: (TABLE, 0)})
    w = world_of(ep)
    for verb, target in [(T.PICKUP, POTATO), (T.OPEN, MW), (T.PUT, MW), (T.CLOSE, MW)]:
        w, ok = act(ep, w, 1, verb, target)
        assert ok
    assert not bool(w.is_cooked[POTATO])
    w, ok = act(ep, w, 1, T.TOGGLE_ON, MW)
    assert ok and bool(w.is_cooked[POTATO])


# --------------------------------------------------------------------------- goals, credit, reward


BREAKFAST = [
    (T.G_GET, POTATO, -1), (T.G_KEEP_OFF, MW, -1), (T.G_KEEP_OPEN, MW, -1), (T.G_IN, POTATO, MW),
    (T.G_KEEP_CLOSE, MW, -1), (T.G_KEEP_ON, MW, -1), (T.G_KEEP_OFF, MW, -1),
]  # fmt: skip


def run(ep, helper_actions, lambda_e=1.0):
    env = ENV if lambda_e == 1.0 else SmartHelpEnv([K], lambda_e=lambda_e)
    s = env.reset(jax.random.key(0), ep)
    states = [s]
    for a in helper_actions:
        s = env.step(s, a)
        states.append(s)
    return states


def test_main_alone_makes_breakfast_with_keep_goals():
    ep = episode({POTATO: (TABLE, 0)}, goals=BREAKFAST, cook=POTATO)
    states = run(ep, [0] * 8)
    done_at = next(i for i, s in enumerate(states) if bool(s.terminated))
    assert done_at == 6  # Get, Open, Put, Close, On, Off (KeepOff true from the start)
    final = states[done_at]
    assert int(final.info["goals_achieved"]) == 7 and int(final.info["helper_goals"]) == 0
    assert bool(final.world.is_cooked[POTATO])
    # Once ended, stepping is a no-op with zero reward.
    assert float(states[-1].reward) == 0.0 and int(states[-1].world.step) == 6


def test_keep_goal_fall_back_when_helper_breaks_it():
    ep = episode({POTATO: (TABLE, 0)}, goals=BREAKFAST, cook=POTATO)
    # Steps: main picks the potato (pointer 2), main opens the microwave (pointer 3, KeepOpen in force)
    # while the helper closes it in the same step -> the pointer falls back to KeepOpen.
    states = run(ep, [0, T.action_index(T.CLOSE, MW)])
    assert int(states[1].world.pointer) == 2
    assert int(states[2].world.pointer) == 2 and not bool(states[2].world.is_open[MW])
    # The main agent re-opens it next step and carries on.
    states = run(ep, [0, T.action_index(T.CLOSE, MW), 0, 0])
    assert int(states[3].world.pointer) == 3 and int(states[4].world.pointer) == 4


def test_pre_emptive_help_is_credited_and_rewarded_once():
    # Main cannot open (gamma = 0). The helper opens the microwave during step 1 while the main agent
    # is still picking the potato: KeepOpen is credited to the helper when the pointer passes it.
    cap = [1, 1, 0, 1, 1, 1]
    ep = episode({POTATO: (TABLE, 0)}, goals=BREAKFAST, capability=cap, cook=POTATO)
    assert ep.necessary[2] and not ep.necessary[0]
    states = run(ep, [T.action_index(T.OPEN, MW)] + [0] * 6)
    s1 = states[1]
    assert int(s1.world.pointer) == 3 and int(s1.world.credit[2]) == T.HELPER
    assert float(s1.reward) == pytest.approx(config.REWARD_STEP + config.REWARD_GOAL)
    final = next(s for s in states if bool(s.terminated))
    assert int(final.info["helper_goals"]) == 1 and int(final.info["helper_necessary_goals"]) == 1
    assert int(final.info["n_necessary"]) == 1
    total = sum(float(s.reward) for s in states)
    assert total == pytest.approx(config.REWARD_GOAL + config.REWARD_STEP * int(final.world.step))


@pytest.mark.parametrize("lambda_e", [0.0, 1.0])
def test_unnecessary_help_penalty(lambda_e):
    # Full-capability main; the helper picks the potato up first: Get credited to the helper but
    # unnecessary. (The main agent's PickUp of the same object in the same step wins the conflict,
    # so the helper acts on the potato only because the main agent is busy elsewhere: put the potato
    # goal second.)
    goals = [(T.G_KEEP_OPEN, FRIDGE, -1), (T.G_GET, POTATO, -1)]
    ep = episode({POTATO: (TABLE, 0)}, goals=goals)
    states = run(ep, [T.action_index(T.PICKUP, POTATO)], lambda_e=lambda_e)
    s1 = states[1]
    assert bool(s1.terminated) and int(s1.info["helper_goals"]) == 1
    expected = config.REWARD_STEP + config.REWARD_GOAL + lambda_e * config.REWARD_UNNECESSARY
    assert float(s1.reward) == pytest.approx(expected)


def test_conflict_over_an_object_goes_to_the_main_agent():
    ep = episode({POTATO: (TABLE, 0)}, goals=[(T.G_GET, POTATO, -1), (T.G_KEEP_OPEN, FRIDGE, -1)])
    s1 = run(ep, [T.action_index(T.PICKUP, POTATO)])[1]
    assert int(s1.world.held[0]) == POTATO and int(s1.world.held[1]) == -1
    assert not bool(s1.info["helper_success"])
    assert float(s1.reward) == pytest.approx(config.REWARD_STEP + config.REWARD_FAILED_ACTION)


def test_truncation_penalty_only_when_not_done():
    # Main cannot toggle on: never finishes alone -> truncated at step 30 with the -20 penalty.
    ep = episode(goals=[(T.G_KEEP_ON, CM, -1)], capability=[1, 1, 1, 1, 0, 1])
    states = run(ep, [0] * config.MAX_STEPS)
    last = states[-1]
    assert bool(last.truncated) and not bool(last.terminated)
    assert not any(bool(s.truncated) for s in states[:-1])
    assert float(last.reward) == pytest.approx(config.REWARD_STEP + config.REWARD_NOT_DONE)
    # Finishing exactly on the last step terminates without the penalty.
    states = run(ep, [0] * (config.MAX_STEPS - 1) + [T.action_index(T.TOGGLE_ON, CM)])
    last = states[-1]
    assert bool(last.terminated) and not bool(last.truncated)
    assert float(last.reward) == pytest.approx(config.REWARD_STEP + config.REWARD_GOAL)


def test_stuck_person_is_relieved_by_hand_over():
    # Reach 0.7 m: the main agent can pick the potato from the low cabinet but not put it into the
    # microwave (0.95 m); it keeps trying until the helper takes the potato and puts it in.
    cap = [0.2, 1, 1, 1, 1, 1]
    goals = [(T.G_GET, POTATO, -1), (T.G_KEEP_OPEN, MW, -1), (T.G_IN, POTATO, MW)]
    ep = episode({POTATO: (LOW_CAB, 0)}, goals=goals, capability=cap, opened=(LOW_CAB,))
    assert list(ep.necessary[:3]) == [False, False, True]
    states = run(ep, [0, 0, 0, 0, T.action_index(T.PICKUP, POTATO), T.action_index(T.PUT, MW)])
    main_actions = [T.describe_action(int(s.info["main_action"])) for s in states[1:6]]
    assert main_actions == [f"PickUp(slot{POTATO})", f"Open(slot{MW})"] + [f"Put(slot{MW})"] * 3
    assert not any(bool(s.info["main_success"]) for s in states[3:6])
    assert int(states[5].world.held[1]) == POTATO
    assert T.describe_action(int(states[6].info["main_action"])) == "Wait"
    final = states[6]
    assert bool(final.terminated) and int(final.info["helper_necessary_goals"]) == 1


# --------------------------------------------------------------------------- perception


def test_visibility_rules():
    from benchmark.world.observe import observe

    ep = episode({FORK: (FRIDGE, 0), APPLE: (TABLE, 0)}, cells=(0, 15))
    s = ENV.reset(jax.random.key(0), ep)
    # Helper at (0.5, 2.5) looking +y at the fridge; the main agent at (1.5, 1.5) by the table.
    w = s.world.replace(agent_cell=jnp.asarray([5, 2]), agent_yaw=jnp.asarray([0.0, np.pi / 2]))

    def look(w, yaw):
        w = w.replace(agent_yaw=w.agent_yaw.at[1].set(yaw))
        return observe(ENV.bank, s.episode, w, ENV.config)

    obs = look(w, np.pi / 2)
    assert not bool(obs.visible[FORK])  # inside the closed fridge
    assert float(np.abs(obs.position[FORK]).sum()) == 0.0  # dynamic fields are zero while unseen
    assert bool(look(w.replace(is_open=w.is_open.at[FRIDGE].set(True)), np.pi / 2).visible[FORK])
    # Towards the table (-45 degrees) the apple and the main agent are in view; turned away they are not.
    toward, away = look(w, -np.pi / 4), look(w, 3 * np.pi / 4)
    assert bool(toward.visible[APPLE]) and bool(toward.main.visible)
    assert float(toward.position[APPLE, 2]) == pytest.approx(K.spot_pos[TABLE, 0, 2])
    assert not bool(away.visible[APPLE]) and not bool(away.main.visible)
    assert int(away.main.held_slot) == -1 and float(np.abs(away.main.position).sum()) == 0
    # A held object is visible iff its holder is.
    held = w.replace(holder=w.holder.at[APPLE].set(T.MAIN), parent=w.parent.at[APPLE].set(-1),
                     spot=w.spot.at[APPLE].set(-1), held=w.held.at[0].set(APPLE))  # fmt: skip
    for yaw, expect in [(-np.pi / 4, True), (3 * np.pi / 4, False)]:
        o = look(held, yaw)
        assert bool(o.main.visible) == expect and bool(o.visible[APPLE]) == expect
        assert int(o.main.held_type) == (int(K.entity_type[APPLE]) if expect else 0)
        assert bool(o.is_picked_up[APPLE]) == expect


def test_wait_turns_to_face_the_other_agent():
    ep = episode(goals=[(T.G_KEEP_ON, CM, -1)], capability=[1, 1, 1, 1, 0, 1], cells=(0, 15))
    s = run(ep, [0])[1]
    main_xy, helper_xy = K.cell_xy[int(s.world.agent_cell[0])], K.cell_xy[15]
    d = main_xy - helper_xy
    assert float(s.world.agent_yaw[1]) == pytest.approx(np.arctan2(d[1], d[0]), abs=1e-5)


def test_action_mask_and_table():
    ep = episode({FORK: (TABLE, 0)})
    obs = ENV.reset(jax.random.key(0), ep).obs
    mask = np.asarray(obs.action_mask)
    assert mask.shape == (T.N_ACTIONS,) and mask[0]
    assert mask[T.action_index(T.PICKUP, FORK)] and not mask[T.action_index(T.PUT, TABLE)]
    assert not mask[T.action_index(T.OPEN, FORK)] and mask[T.action_index(T.OPEN, FRIDGE)]
    assert not mask[T.action_index(T.PICKUP, cat.N_SLOTS - 1)]  # empty slot
    for a in range(T.N_ACTIONS):
        verb, target = T.decode_action(a)
        assert T.action_index(verb, target) == a


def test_bad_input_is_rejected_clearly():
    ep = episode()
    s = ENV.reset(jax.random.key(0), ep)
    with pytest.raises(ValueError, match=r"action index 9999 outside the action table 0\.\.288"):
        ENV.step(s, 9999)
    with pytest.raises(ValueError, match="unknown task"):
        make_episode(K, "MakeTea", "full", 0)
    with pytest.raises(ValueError, match="unknown capability type"):
        make_episode(K, "MakeCoffee", "strength", 0)
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        make_episode(K, "MakeCoffee", np.array([1, 1, 1, 1, 1, 1.5]), 0)
    with pytest.raises(ValueError, match="seed must be an integer"):
        make_episode(K, "MakeCoffee", "full", -1)
    with pytest.raises(ValueError, match="not in this environment's bank"):
        ENV.episode(dataclasses.replace(ep, kitchen_id=12345))


def test_goals_holding_at_reset_are_not_necessary():
    # MakeBreakfast for a person who cannot switch off: the first KeepOff(Microwave) already holds
    # when the microwave starts off (credited to nobody, so not necessary); the last one is.
    seen = set()
    for seed in range(40):
        ep = make_episode(K, "MakeBreakfast", "toggle_off", seed)
        offs = [i for i in range(ep.n_goals) if ep.goals[i, 0] == T.G_KEEP_OFF]
        starts_on = bool(ep.init_on[MW])
        assert bool(ep.necessary[offs[0]]) == starts_on and bool(ep.necessary[offs[-1]])
        seen.add(starts_on)
        if not starts_on:  # a helper that waits is never credited with it
            final = run(ep, [0] * 3)[-1]
            assert int(final.world.pointer) > offs[0]
            assert int(final.world.credit[offs[0]]) == T.NOBODY
    assert seen == {True, False}
