"""A compiled physical kitchen as raw MuJoCo model/data plus index arrays, and the actuator facts
set on it by raw index (no dm_control needed: a scene exported by `benchmark.mjx.scene` loads here
too, e.g. on a machine without dm_control).

* `set_capability`: reach = alpha + 0.5 m as the lift slide's upper limit, lift force = beta * g
  (+ headroom) as the lift actuator's force range (SPEC 3);
* `engage_interlocks`: the Microwave's solenoid, engaged from its own sensed state before anything
  pushes on it (door locked shut while it is on, switch locked off while the door is open).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import mujoco
import numpy as np

from benchmark.kitchens.kitchen import Kitchen
from benchmark.physics import params as P


@dataclasses.dataclass
class KitchenScene:
    """A compiled kitchen arena with the raw indices the planner and read-back use."""

    kitchen: Kitchen
    arena: Any  # the KitchenArena (None for a scene loaded from an export)
    physics: Any  # its mjcf.Physics (None likewise)
    model: mujoco.MjModel
    data: mujoco.MjData
    obj_slots: np.ndarray  # int [n_obj] object slots present
    obj_qadr: np.ndarray  # [N] freejoint qpos address (-1 if absent)
    obj_dadr: np.ndarray  # [N] freejoint dof address
    obj_body: np.ndarray  # [N] body id
    obj_geom: np.ndarray  # [N] collision geom id
    spot_site: np.ndarray  # [F, S] site id (-1 none)
    door_q: np.ndarray  # [F] qpos address of the door hinge / drawer slide (-1 none)
    door_d: np.ndarray  # [F] dof address
    door_kind: np.ndarray  # [F] 0 none, 1 hinge door, 2 drawer
    switch_q: np.ndarray  # [F]
    switch_d: np.ndarray  # [F]
    weld: np.ndarray  # [2, N] equality ids (-1 none)
    base_q: np.ndarray  # [2, 3] qpos addresses of base x, y, yaw
    base_d: np.ndarray  # [2, 3] their dof addresses
    hand_q: np.ndarray  # [2, 3] qpos addresses of the hand x, y, z
    hand_d: np.ndarray  # [2, 3]
    hand_act: np.ndarray  # [2, 3] actuator ids x, y, lift
    hand_body: np.ndarray  # [2]
    lift_joint: np.ndarray  # [2] joint ids of the lift slides
    lock_eq: np.ndarray  # [n_microwaves, 2] interlock equality ids (door lock, switch lock)
    lock_fixture: np.ndarray  # [n_microwaves] fixture index of each microwave


def set_capability(scene: KitchenScene, agent: int, capability) -> None:
    """Actuator facts of a capability on agent `agent`'s hand (see `entities.Agent`)."""
    alpha, beta = float(capability[0]), float(capability[1])
    scene.model.jnt_range[scene.lift_joint[agent]] = [P.HAND_MIN_Z, alpha + P.REACH_OFFSET]
    f = beta * P.GRAVITY * (1.0 + P.LIFT_HEADROOM)
    scene.model.actuator_forcerange[scene.hand_act[agent, 2]] = [-f, f]


def engage_interlocks(scene: KitchenScene) -> None:
    """Every Microwave's interlock from its sensed door angle and switch latch."""
    q, active = scene.data.qpos, scene.data.eq_active
    for (door_lock, switch_lock), f in zip(scene.lock_eq, scene.lock_fixture, strict=True):
        active[door_lock] = q[scene.switch_q[f]] > P.SWITCH_ON_READ
        active[switch_lock] = q[scene.door_q[f]] > P.DOOR_OPEN_READ


def from_export(kitchen: Kitchen, model: mujoco.MjModel, index) -> KitchenScene:
    """A scene from an exported model and its `benchmark.mjx.scene.SceneIndex`."""
    fields = {f.name for f in dataclasses.fields(KitchenScene)}
    kw = {k: np.asarray(v) for k, v in dataclasses.asdict(index).items() if k in fields}
    return KitchenScene(kitchen=kitchen, arena=None, physics=None, model=model,
                        data=mujoco.MjData(model), **kw)  # fmt: skip
