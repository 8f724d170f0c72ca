"""The MJX backend: the physics backend's kitchens batched on an accelerator with `mujoco.mjx`.

* `scene`: the compiled physical kitchen as a plain MuJoCo model plus index arrays, exported once per
  kitchen (so machines without dm_control load them) and put on device;
* `planner`: the low-level planner in JAX (one intentional action as bounded, masked phases of
  `mjx.step`), with the symbolic read-back;
* `env`: `MjxEnv`, the runner's backend (one episode at a time, like the CPU backends) and
  `MjxBatch`, many episodes of one kitchen stepped with `jit(vmap(...))`.
"""
