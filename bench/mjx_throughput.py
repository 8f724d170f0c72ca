"""Throughput of the MJX backend against C MuJoCo on a physical kitchen (issue 10, deliverable 4).

    python bench/mjx_throughput.py [--quick] [--kitchen 20] [--impls jax,warp]
        [--batches 1,256,1024,4096,16384,32768] [--parts physics,c,profile,intentional] [--tag gpu]

All parts run in one process (the C baselines in subprocesses of the same call), so every ratio is
against a baseline measured on the same machine in the same run:

* ``physics``: physics steps/s vs batch size of ``jit(vmap(mjx.step))`` for each MJX implementation
  (``impl="jax"``, ``impl="warp"``: MuJoCo Warp through MJX), from the kitchen's states right
  after an episode reset (the physics backend's ``place_episode`` + settle, recorded once with
  ``--export-states``), with the hands driven to other targets (``load="moving"``) so the step is
  not a resting scene. Steps run in jitted chunks of ``--chunk`` steps (``lax.scan``); compile time
  is timed apart (``lower().compile()``); each rate is the median of ``--repeats`` timed runs
  after a warm-up, synchronised with ``block_until_ready``.
* ``c``: the same model and states stepped by C MuJoCo (``mujoco.rollout.Rollout``) on 1 thread and
  on all cores, with sleeping enabled (the physics backend's setting) and disabled.
* ``profile``: where an MJX ``impl="jax"`` step spends its time at one batch size (smooth dynamics,
  collision, constraint assembly, solver) plus the static sizes that bound it (contact slots,
  constraint rows, solver iterations used).
* ``intentional``: intentional (helper) steps/s vs batch size of the lead's ``MjxBatch`` (the main
  agent's expert and the JAX planner inside; helper actions uniform over the observation's
  ``action_mask``), against ``PhysicsEnv`` (the C backend) in one process pinned to one core and in
  one process per core. Skipped with a note while ``benchmark.mjx.env.MjxBatch`` does not exist.

A missing or failing implementation (warp-lang not installed, out of memory, an unsupported model
feature) is recorded with its error in the JSON instead of stopping the run. The last stdout line
is one JSON object (``bench/common.py``), also saved as ``bench/results/mjx_throughput[_TAG].json``
with the command line; ``value`` is the best MJX physics steps/s, ``baseline`` C MuJoCo on one
core (sleeping enabled, as the physics backend runs). Goals (issue 10): >= 1e6 physics steps/s on
one H100; intentional steps >= 50x one CPU core.
"""

from __future__ import annotations

import argparse
import copy
import json
import multiprocessing as mp
import os
import shlex
import signal
import sys
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

import numpy as np  # noqa: E402

from benchmark.physics import params as P  # noqa: E402

STATE_SPEC_NAME = "mjSTATE_FULLPHYSICS"
MOVE = np.array([0.35, -0.25, 0.25])  # hand x, y, lift target offsets of the "moving" load (m)
T0 = time.perf_counter()
DEADLINE = float("inf")  # perf_counter time after which remaining measurements are skipped
ENV_RECORDED = ("XLA_PYTHON_CLIENT_MEM_FRACTION", "XLA_PYTHON_CLIENT_PREALLOCATE", "XLA_FLAGS",
                "JAX_PLATFORMS", "CUDA_VISIBLE_DEVICES")  # fmt: skip


def log(msg: str) -> None:
    print(msg, flush=True)


def short_error(e: BaseException, limit: int = 600) -> str:
    text = f"{type(e).__name__}: {e}"
    return text if len(text) <= limit else text[:limit] + " ..."


# ----------------------------------------------------------------------------- states


def states_path(kitchen: int) -> Path:
    from benchmark.mjx.scene import scene_dir

    return scene_dir() / f"states_{kitchen}.npz"


def export_states(kitchen: int, n: int) -> Path:
    """Record the physics state after `PhysicsEnv.reset` of n sample episodes of one kitchen
    (needs a machine that builds the physics backend's scenes)."""
    import jax
    import mujoco

    from benchmark.mjx.scene import load_scene
    from benchmark.physics.env import PhysicsEnv
    from benchmark.physics.parity import sample_episodes

    model, _ = load_scene(kitchen)
    env = PhysicsEnv([kitchen])
    data = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    size = mujoco.mj_stateSize(model, spec)
    rows = {k: [] for k in STATE_FIELDS}
    for ep in sample_episodes(n, [kitchen]):
        s = env.reset(jax.random.key(0), env.episode(ep))
        mujoco.mj_resetData(model, data)
        mujoco.mj_setState(model, data, np.asarray(s.info["physics_state"])[:size], spec)
        for k in rows:
            rows[k].append(np.array(getattr(data, k)))
    path = states_path(kitchen)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **{k: np.stack(v) for k, v in rows.items()})
    return path


def load_states(kitchen: int, load: str) -> dict[str, np.ndarray]:
    path = states_path(kitchen)
    if not path.exists():
        raise FileNotFoundError(
            f"no recorded reset states at {path}; run `python bench/mjx_throughput.py "
            f"--export-states --kitchen {kitchen}` where the physics backend builds scenes"
        )
    with np.load(path) as z:
        st = {k: np.asarray(z[k]) for k in z.files}
    if load == "moving":  # drive both hands to other targets: bodies move, contacts change
        st["ctrl"] = st["ctrl"] + np.tile(MOVE, st["ctrl"].shape[1] // 3)[None]
    return st


STATE_FIELDS = ("qpos", "qvel", "act", "ctrl", "eq_active")  # what `--export-states` records


def set_recorded_state(model, data, st: dict[str, np.ndarray], i: int) -> None:
    """Reset `data` and load recorded state `i` into it (C MuJoCo)."""
    import mujoco

    mujoco.mj_resetData(model, data)
    for k in STATE_FIELDS:
        getattr(data, k)[:] = st[k][i]


def c_states(model, st: dict[str, np.ndarray], batch: int) -> tuple[np.ndarray, np.ndarray]:
    """Initial full-physics states and controls [batch, nu] for `mujoco.rollout`."""
    import mujoco

    spec = getattr(mujoco.mjtState, STATE_SPEC_NAME)
    data = mujoco.MjData(model)
    n = len(st["qpos"])
    init = np.empty((batch, mujoco.mj_stateSize(model, spec)))
    for b in range(batch):
        set_recorded_state(model, data, st, b % n)
        mujoco.mj_getState(model, data, init[b], spec)
    ctrl = st["ctrl"][np.arange(batch) % n]
    return init, ctrl


def model_with(model, sleep: bool):
    import mujoco

    m = copy.copy(model)
    bit = int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    m.opt.enableflags = (m.opt.enableflags | bit) if sleep else (m.opt.enableflags & ~bit)
    return m


def contact_sizes(model, st: dict[str, np.ndarray], nstep: int = 100) -> dict:
    """Largest contact and constraint counts C MuJoCo sees from these states, and MuJoCo Warp's
    buffers sized from them (twice each, with a floor): contacts per world (`nacon_per_world`;
    Warp allocates batch × that for all worlds together) and constraint rows per world
    (`njmax`)."""
    import mujoco

    m = model_with(model, sleep=False)
    d = mujoco.MjData(m)
    ncon = nefc = 0
    for i in range(len(st["qpos"])):
        set_recorded_state(m, d, st, i)
        for _ in range(nstep):
            mujoco.mj_step(m, d)
            ncon, nefc = max(ncon, d.ncon), max(nefc, d.nefc)
    return {"max_ncon": int(ncon), "max_nefc": int(nefc), "steps_checked": nstep,
            "nacon_per_world": max(16, 2 * int(ncon)), "njmax": max(64, 2 * int(nefc))}  # fmt: skip


def c_agreement(model, st: dict[str, np.ndarray], qpos: np.ndarray, nstep: int) -> dict:
    """How far MJX's worlds end from C MuJoCo's after the same `nstep` steps from the recorded
    states (world b from state b % n; sleeping off, as MJX has none): the largest distance of a
    free body's position, and the largest difference of any `qpos` entry. A check that the
    batched engine simulates the kitchen at all, next to its speed."""
    import mujoco

    m = model_with(model, sleep=False)
    d = mujoco.MjData(m)
    free = [
        int(m.jnt_qposadr[j]) for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
    ]
    n = len(st["qpos"])
    worst_m = worst_q = 0.0
    for b in range(len(qpos)):
        set_recorded_state(m, d, st, b % n)
        for _ in range(nstep):
            mujoco.mj_step(m, d)
        gap = np.asarray(qpos[b], float) - d.qpos
        worst_q = max(worst_q, float(np.abs(gap).max()))
        if free:
            worst_m = max(worst_m, float(max(np.linalg.norm(gap[a : a + 3]) for a in free)))
    return {"worlds": len(qpos), "steps": nstep, "max_free_body_distance_m": worst_m,
            "max_qpos_difference": worst_q}  # fmt: skip


# ----------------------------------------------------------------------------- C MuJoCo


def c_physics(model, st, threads: list[int], nstep: int, target_s: float, repeats: int) -> list:
    """C MuJoCo physics steps/s (`mujoco.rollout.Rollout`), sleeping on and off, per thread count.
    The batch is sized from a short calibration rollout so each timed run lasts about target_s."""
    import mujoco
    from mujoco import rollout

    rows = []
    for sleep in (True, False):
        m = model_with(model, sleep)
        for nthread in threads:
            datas = [mujoco.MjData(m) for _ in range(nthread)]
            with rollout.Rollout(nthread=nthread) as r:
                init, ctrl = c_states(m, st, nthread)
                control = np.repeat(ctrl[:, None, :], nstep, axis=1)
                t0 = time.perf_counter()
                r.rollout(m, datas, init, control, nstep=nstep)  # warm-up and calibration
                rate = nthread * nstep / (time.perf_counter() - t0)
                per = max(1, round(target_s * rate / (nstep * nthread)))
                batch = nthread * per
                init, ctrl = c_states(m, st, batch)
                control = np.repeat(ctrl[:, None, :], nstep, axis=1)
                times = []
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    r.rollout(m, datas, init, control, nstep=nstep)
                    times.append(time.perf_counter() - t0)
            t = float(np.median(times))
            rows.append({"sleep": sleep, "threads": nthread, "batch": batch, "nstep": nstep,
                         "steps_per_s": batch * nstep / t, "seconds": t})  # fmt: skip
            log(f"  C MuJoCo sleep={sleep!s:5} threads={nthread:2d}: "
                f"{rows[-1]['steps_per_s']:12.0f} physics steps/s")  # fmt: skip
    return rows


# ----------------------------------------------------------------------------- MJX physics


def mjx_available(impl: str) -> str | None:
    """None if the implementation can run here, else why not."""
    try:
        from mujoco import mjx  # noqa: F401
    except Exception as e:  # noqa: BLE001
        return f"mujoco.mjx import failed: {short_error(e)}"
    if impl == "warp":
        import mujoco.mjx.warp as mjxw

        if not mjxw.WARP_INSTALLED:
            return "warp-lang is not installed (pip install warp-lang==1.18.0)"
        if mjxw.mujoco_warp is None:
            return "MJX's vendored mujoco_warp failed to import"
    return None


def mjx_batch_data(model, st, impl: str, batch: int, sizes: dict):
    """A batch of MJX Data from the recorded states (state b = states[b % n]). No forward here:
    `mjx.step` computes it, and a jitted forward would be one more long compile per batch size."""
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    n = len(st["qpos"])
    arrays = {k: jnp.asarray(v[np.arange(batch) % n]) for k, v in st.items()}
    kw = {}
    from benchmark.mjx.env import device_scene

    if impl == "warp":  # Warp allocates contacts for all worlds together, constraints per world
        kw = {"naconmax": batch * sizes["nacon_per_world"], "njmax": sizes["njmax"]}
    model = device_scene(model, impl)

    def init(a):
        d = mjx.make_data(model, impl=impl, **kw)
        return d.replace(qpos=a["qpos"], qvel=a["qvel"], act=a["act"], ctrl=a["ctrl"],
                         eq_active=a["eq_active"])  # fmt: skip

    return jax.jit(jax.vmap(init))(arrays)


def time_chunks(run, args, calls_for, repeats: int) -> tuple[float, int]:
    """Median seconds of `calls` back-to-back calls of `run` (calls sized by a first timing)."""
    import jax

    t0 = time.perf_counter()
    out = jax.block_until_ready(run(*args))  # warm-up (compiled already)
    first = time.perf_counter() - t0
    calls = calls_for(first)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            out = run(*args)
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), calls


class Stopped(Exception):
    """SIGTERM (an outer time limit): the measurement in progress is abandoned, the rest skipped."""


def _stop(signum, frame) -> None:
    global DEADLINE
    DEADLINE = 0.0
    raise Stopped("stopped by SIGTERM (time limit)")


def guarded(into: dict, key: str, fn):
    """``into[key] = fn()``; an unexpected failure is recorded there instead of losing the run.

    Returns the rows measured (a list, or a dict's ``rows``), empty after a failure.
    """
    try:
        into[key] = fn()
    except Exception as e:  # noqa: BLE001 - any failure of one part must not lose the others
        into[key] = {
            "error": short_error(e),
            "traceback": traceback.format_exc()[-1500:],
            "rows": [],
        }
        log(f"  {key}: {into[key]['error'][:300]}")
    value = into[key]
    return value if isinstance(value, list) else value.get("rows", [])


def over_budget() -> bool:
    return time.perf_counter() > DEADLINE


def calls_for(target_s: float, cap: int):
    return lambda first: int(np.clip(round(target_s / max(first, 1e-6)), 1, cap))


def mjx_physics(
    model, st, impl, batches, chunk, target_s, repeats, sizes, profile_batch, warp_iterations=None
) -> dict:
    import jax
    from mujoco import mjx

    from benchmark.mjx.env import device_scene

    why = mjx_available(impl)
    if why:
        log(f"  MJX impl={impl}: skipped ({why})")
        return {"skipped": why, "rows": []}
    out: dict = {"rows": []}
    try:
        t0 = time.perf_counter()
        mx = mjx.put_model(device_scene(model, impl), impl=impl)
        out["put_model_s"] = time.perf_counter() - t0
        if impl == "warp" and warp_iterations:  # on the device model, as the Warp kitchen sets it
            mx = mx.replace(opt=mx.opt.replace(iterations=warp_iterations))
        out["solver_iterations_cap"] = int(mx.opt.iterations)
    except Exception as e:  # noqa: BLE001
        out["error"] = f"put_model: {short_error(e)}"
        log(f"  MJX impl={impl}: {out['error']}")
        return out
    vstep = jax.vmap(mjx.step, in_axes=(None, 0))

    def chunk_fn(m, d):
        return jax.lax.scan(lambda d, _: (vstep(m, d), None), d, None, length=chunk)[0]

    run = jax.jit(chunk_fn)
    for batch in batches:
        if over_budget():
            out.setdefault("not_run", []).append(batch)
            continue
        row = {"batch": batch, "chunk": chunk}
        try:
            t0 = time.perf_counter()
            d = jax.block_until_ready(mjx_batch_data(model, st, impl, batch, sizes))
            row["init_s"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            compiled = run.lower(mx, d).compile()
            row["compile_s"] = time.perf_counter() - t0
            t, calls = time_chunks(compiled, (mx, d), calls_for(target_s, 2000), repeats)
            row.update(calls=calls, seconds=t, steps_per_s=batch * chunk * calls / t)
            row["ms_per_step"] = 1e3 * t / (calls * chunk)
            d = jax.block_until_ready(compiled(mx, d))  # one chunk from the recorded states
            row["finite"] = bool(np.isfinite(np.asarray(d.qpos)).all())
            row["vs_c"] = c_agreement(model, st, np.asarray(d.qpos[: len(st["qpos"])]), chunk)
            if impl == "jax":
                row["ncon_max"] = int(np.asarray((d._impl.contact.dist < 0).sum(-1)).max())
            log(f"  MJX impl={impl} batch={batch:6d}: {row['steps_per_s']:12.0f} physics steps/s "
                f"(compile {row['compile_s']:.1f} s; after {chunk} steps the free bodies are "
                f"within {row['vs_c']['max_free_body_distance_m']:.2g} m of C MuJoCo's)")  # fmt: skip
            if batch == profile_batch and not over_budget():
                try:
                    out["profile"] = mjx_profile(mx, d, impl, chunk, repeats, target_s)
                    out["profile"]["whole_step_ms"] = row["ms_per_step"]
                except Exception as e:  # noqa: BLE001
                    out["profile"] = {"error": short_error(e)}
            del d
        except Exception as e:  # noqa: BLE001 -- out of memory or an unsupported feature
            row["error"] = short_error(e)
            log(f"  MJX impl={impl} batch={batch}: {row['error'][:300]}")
            out["rows"].append(row)
            break
        out["rows"].append(row)
    return out


def mjx_profile(mx, d, impl: str, chunk: int, repeats: int, target_s: float) -> dict:
    """Time the pieces of a step (same batch, same data: the state after a chunk of steps) and
    report the static sizes that bound it. Each piece is its own jitted call, run back to back on
    the same input: inside one loop XLA would hoist a piece whose inputs pass through unchanged.
    Unchanged fields of the output are the input buffers (JAX forwards them), so no copy is
    timed. MJX's JAX solver does not report its iteration count; it is estimated from the solver
    run with the model's cap and with 1 and 2 iterations (a `while_loop` under `vmap` runs until
    the slowest episode of the batch is done)."""
    import jax
    from mujoco import mjx

    if impl == "jax":
        from mujoco.mjx._src import collision_driver as cd
        from mujoco.mjx._src import constraint, smooth, solver

        def smooth_part(m, d):
            for f in (smooth.kinematics, smooth.com_pos, smooth.camlight, smooth.tendon,
                      smooth.crb, smooth.tendon_armature, smooth.factor_m):  # fmt: skip
                d = f(m, d)
            return d

        def velocity_part(m, d):
            d = smooth.transmission(m, d)
            d = mjx.fwd_velocity(m, d)
            d = mjx.fwd_actuation(m, d)
            return mjx.fwd_acceleration(m, d)

        def solver_iters(n):
            def f(m, d):
                return solver.solve(m.replace(opt=m.opt.replace(iterations=n)), d)

            return f

        pieces = {
            "smooth (kinematics..factor_m)": smooth_part,
            "collision": cd.collision,
            "make_constraint": constraint.make_constraint,
            "velocity+actuation+acceleration": velocity_part,
            "solver": solver.solve,
            "solver, 1 iteration": solver_iters(1),
            "solver, 2 iterations": solver_iters(2),
        }
        impl_d = d._impl
        out = {
            "contact_slots": int(impl_d.contact.dist.shape[-1]),
            "contacts_active_max": int(np.asarray((impl_d.contact.dist < 0).sum(-1)).max()),
            "contacts_active_mean": float(np.asarray((impl_d.contact.dist < 0).sum(-1)).mean()),
            "constraint_rows": int(impl_d.efc_J.shape[-2]),
            "solver_iterations_cap": int(mx.opt.iterations),
            "ls_iterations_cap": int(mx.opt.ls_iterations),
        }
    else:
        from mujoco.mjx.warp import collision_driver as wc
        from mujoco.mjx.warp import forward as wf
        from mujoco.mjx.warp import smooth as ws

        pieces = {"kinematics": ws.kinematics, "collision": wc.collision, "forward": wf.forward}
        out = {}
    out.update(batch=int(d.qpos.shape[0]), impl=impl, pieces_ms={})
    for name, fn in pieces.items():
        if over_budget():
            out.setdefault("not_run", []).append(name)
            continue
        t0 = time.perf_counter()
        compiled = jax.jit(jax.vmap(fn, in_axes=(None, 0))).lower(mx, d).compile()
        compile_s = time.perf_counter() - t0
        t, calls = time_chunks(compiled, (mx, d), calls_for(target_s, 500), repeats)
        out["pieces_ms"][name] = 1e3 * t / calls
        log(f"  profile impl={impl} batch={out['batch']} {name:34s} "
            f"{out['pieces_ms'][name]:9.3f} ms per batched call (compile {compile_s:.1f} s)")  # fmt: skip
    pm = out["pieces_ms"]
    if {"solver", "solver, 1 iteration", "solver, 2 iterations"} <= set(pm):
        per_iter = max(pm["solver, 2 iterations"] - pm["solver, 1 iteration"], 1e-9)
        out["solver_ms_per_iteration"] = per_iter
        out["solver_iterations_estimate"] = (
            1 + (pm["solver"] - pm["solver, 1 iteration"]) / per_iter
        )
    return out


# ----------------------------------------------------------------------------- intentional steps


def _random_actions(rng: np.random.Generator, mask: np.ndarray) -> np.ndarray:
    """Uniform over each row's allowed actions (a random valid helper)."""
    mask = np.asarray(mask, bool).reshape(-1, mask.shape[-1])
    u = rng.random(mask.shape) * mask
    return u.argmax(axis=1).astype(np.int32)


def _async_run(
    b, episodes, batch: int, steps: int, ticks: int, every: int, rng, steady: bool = False
) -> tuple[float, int, int, int]:
    """`MjxBatch.advance` with a random valid helper. Fixed work (default): until every episode
    has done `steps` intentional steps (or has ended), as lockstep runs `steps` steps of every
    episode; the run then waits for its slowest episode's last steps. Steady (`steady=True`):
    every episode keeps going until the batch has done `batch * steps` steps in all, as a stream
    of episodes would (episodes whose steps are quicker do more of them). Returns (seconds in
    advance calls, steps done, their substeps, advance calls); the host's choice of actions is
    not timed."""
    import jax

    s = jax.block_until_ready(b.reset_async(episodes))
    count = np.zeros(batch, int)
    substeps = calls = 0
    t = 0.0
    while True:
        ended = np.asarray(s.state.terminated) | np.asarray(s.state.truncated)
        ready = np.asarray(s.ready)
        go = ready & ~ended & ((count < steps) | steady)
        if (steady and count.sum() >= batch * steps) or (not go.any() and ready.all()):
            break  # done (or every episode has ended)
        actions = _random_actions(rng, np.asarray(s.state.obs.action_mask))
        t0 = time.perf_counter()
        s = jax.block_until_ready(b.advance(s, actions, go=go, ticks=ticks, every=every))
        t += time.perf_counter() - t0
        calls += 1
        fin = np.asarray(s.stepped)
        count += fin
        substeps += int(np.asarray(s.state.info["substeps"])[fin].sum())
    return t, int(count.sum()), substeps, calls


def _async_pieces(b, s, repeats: int) -> dict:
    """ms per batched call of the three pieces `MjxBatch.advance` serves, each its own jitted call
    on the same mid-step batch: beginning a sub-action, one physics iteration, finishing one
    (read-back, progress and the new state). Tells what `every` amortises."""
    import functools

    import jax

    from benchmark.mjx import env as E
    from benchmark.mjx import planner as pl

    km = b.kitchen_model(s.state.reward.shape[0])
    mx, ix, bank, cfg = km.mx, km.ix, b.bank, b.config
    ep = s.state.episode
    fns = {
        "begin": (jax.jit(jax.vmap(functools.partial(E._begin, mx, ix, bank))), (ep, s.job)),
        "physics_iteration": (
            jax.jit(jax.vmap(lambda lp, e: pl.physics_iteration(mx, lp, ix, e))),
            (s.job.lp, ep),
        ),  # fmt: skip
        "finish": (
            jax.jit(jax.vmap(functools.partial(E._finish, mx, ix, bank, cfg))),
            (s.state, s.job),
        ),  # fmt: skip
    }
    out = {}
    for name, (fn, args) in fns.items():
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        compile_s = time.perf_counter() - t0
        times = []
        for _ in range(max(repeats, 3)):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*args))
            times.append(time.perf_counter() - t0)
        out[name] = {"ms": 1e3 * float(np.median(times)), "compile_s": compile_s}
    return out


class _NotAsked(Exception):
    """A measurement the command line did not ask for."""


def mjx_intentional(
    kitchen, impl, batches, steps, repeats, ticks: int = 0, everys=(4,), lockstep: bool = True,
    steady: bool = False, fixed: bool = True,
) -> dict:  # fmt: skip
    """Intentional steps/s of `MjxBatch`: lockstep (bs = b.reset(episodes); bs = b.step(bs,
    actions)) and, with `ticks` > 0, asynchronous (`b.advance(s, actions, ticks=ticks,
    every=every)`) for each of `everys`."""
    import jax

    try:
        from benchmark.mjx.env import MjxBatch
    except ImportError as e:
        why = f"benchmark.mjx.env.MjxBatch not available: {short_error(e)}"
        return {"skipped": why, "rows": []}
    why = mjx_available(impl)
    if why:
        return {"skipped": why, "rows": []}
    from benchmark.physics.parity import sample_episodes

    out: dict = {"rows": []}
    try:
        t0 = time.perf_counter()
        b = MjxBatch(kitchen, impl=impl)
        out["build_s"] = time.perf_counter() - t0
    except Exception as e:  # noqa: BLE001
        out["error"] = f"MjxBatch({kitchen}, impl={impl!r}): {short_error(e)}"
        log(f"  {out['error'][:300]}")
        return out

    def mask(bs):
        return np.asarray(bs.state.obs.action_mask)

    for batch in batches:
        if over_budget():
            out.setdefault("not_run", []).append(batch)
            continue
        row = {"batch": batch, "steps": steps}
        rng = np.random.default_rng(0)
        try:
            episodes = sample_episodes(batch, [kitchen])
            if not lockstep:
                raise _NotAsked("lockstep not asked for (--int-modes)")
            if impl == "warp":
                raise _NotAsked("lockstep needs impl='jax'; Warp runs advance only")
            t0 = time.perf_counter()
            bs = jax.block_until_ready(b.reset(episodes))
            row["first_reset_s"] = time.perf_counter() - t0  # compile included
            t0 = time.perf_counter()
            bs = jax.block_until_ready(b.step(bs, _random_actions(rng, mask(bs))))
            row["first_step_s"] = time.perf_counter() - t0  # compile included
            times, resets = [], []
            for rep in range(repeats + 1):  # the first, untimed: the first runs are slower
                t0 = time.perf_counter()
                bs = jax.block_until_ready(b.reset(episodes))
                if rep:
                    resets.append(time.perf_counter() - t0)
                substeps, t = 0, 0.0
                for _ in range(steps):  # the helper's choice (host) is not timed
                    actions = _random_actions(rng, mask(bs))
                    t0 = time.perf_counter()
                    bs = jax.block_until_ready(b.step(bs, actions))
                    t += time.perf_counter() - t0
                    substeps += int(np.asarray(bs.state.info["substeps"]).sum())
                if rep:
                    times.append(t)
            t = float(np.median(times))
            row.update(seconds=t, steps_per_s=batch * steps / t, reset_s=float(np.median(resets)),
                       substeps_per_step=substeps / (batch * steps),
                       physics_steps_per_s=substeps / t)  # fmt: skip
            log(f"  MjxBatch impl={impl} batch={batch:6d}: {row['steps_per_s']:10.1f} intentional "
                f"steps/s ({row['substeps_per_step']:.0f} substeps/step, first step "
                f"{row['first_step_s']:.0f} s)")  # fmt: skip
        except _NotAsked as e:
            row["skipped"] = str(e)
        except Exception as e:  # noqa: BLE001
            row["error"] = short_error(e)
            log(f"  MjxBatch impl={impl} batch={batch}: {row['error'][:300]}")
            out["rows"].append(row)
            break
        out["rows"].append(row)
        asked = [(e, False) for e in everys] if fixed else []
        asked += [(everys[0], True)] if steady and everys else []
        for every, steady_run in asked if ticks > 0 else ():
            if over_budget():
                break
            arow = {"batch": batch, "steps": steps, "mode": "async", "ticks": ticks, "every": every,
                    "protocol": "steady" if steady_run else "fixed"}  # fmt: skip
            try:
                t0 = time.perf_counter()
                s = jax.block_until_ready(b.reset_async(episodes))
                arow["first_reset_s"] = time.perf_counter() - t0  # compile included
                arow["nonfinite_worlds_after_reset"] = _nonfinite_worlds(s)
                t0 = time.perf_counter()
                acts = _random_actions(rng, np.asarray(s.state.obs.action_mask))
                s = jax.block_until_ready(b.advance(s, acts, ticks=ticks, every=every))
                arow["first_step_s"] = time.perf_counter() - t0  # first advance, compile included
                arow["nonfinite_worlds_after_advance"] = _nonfinite_worlds(s)
                runs = [
                    _async_run(b, episodes, batch, steps, ticks, every, rng, steady_run)
                    for _ in range(repeats + 1)
                ][1:]  # the first, untimed, as for lockstep
                t, n, sub, calls = sorted(runs, key=lambda r: r[0] / max(r[1], 1))[len(runs) // 2]
                arow.update(seconds=t, steps_done=n, advance_calls=calls, steps_per_s=n / t,
                            substeps_per_step=sub / max(n, 1), physics_steps_per_s=sub / t,
                            vs_lockstep=(n / t) / row["steps_per_s"] if "steps_per_s" in row
                            else None)  # fmt: skip
                log(f"  MjxBatch impl={impl} batch={batch:6d} async ticks={ticks} every={every} "
                    f"{arow['protocol']}: "
                    f"{arow['steps_per_s']:10.1f} intentional steps/s (vs lockstep "
                    f"{arow['vs_lockstep'] or float('nan'):.2f}x, {calls} advance calls, "
                    f"{arow['nonfinite_worlds_after_reset']}/"
                    f"{arow['nonfinite_worlds_after_advance']} non-finite worlds after the first "
                    "reset/advance)")  # fmt: skip
            except Exception as e:  # noqa: BLE001
                arow["error"] = short_error(e)
                log(f"  MjxBatch impl={impl} batch={batch} async: {arow['error'][:300]}")
            out["rows"].append(arow)
        if ticks > 0 and everys and not over_budget():
            try:
                s = b.reset_async(episodes)
                s = b.advance(s, _random_actions(rng, np.asarray(s.state.obs.action_mask)), ticks=3)
                pieces = _async_pieces(b, s, repeats)
                out.setdefault("async_pieces", {})[str(batch)] = pieces
                log(f"  MjxBatch impl={impl} batch={batch:6d} advance pieces (ms per batched call): "
                    + ", ".join(f"{k} {v['ms']:.1f}" for k, v in pieces.items()))  # fmt: skip
            except Exception as e:  # noqa: BLE001
                out.setdefault("async_pieces", {})[str(batch)] = {"error": short_error(e)}
    return out


def _nonfinite_worlds(s) -> int:
    """Worlds of an asynchronous batch whose bodies are no longer finite (a diverged solve: the
    throughput of such a batch is not a valid measurement)."""
    qpos = np.asarray(s.physics.data.qpos)
    return int((~np.isfinite(qpos).all(axis=-1)).sum())


def _physics_worker(args) -> dict:
    """One process, pinned to one core: PhysicsEnv with a random valid helper for `seconds`."""
    kitchen, core, seconds, seed, barrier = args
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {core})
    import jax

    from benchmark.jaxcache import enable_compilation_cache
    from benchmark.physics.env import PhysicsEnv
    from benchmark.physics.parity import sample_episodes

    enable_compilation_cache()
    episodes = sample_episodes(17 * 4, [kitchen])
    env = PhysicsEnv([kitchen])
    rng = np.random.default_rng(seed)

    def episode(i):
        s = env.reset(jax.random.key(0), env.episode(episodes[i % len(episodes)]))
        return s

    s = episode(seed)  # build the scene and compile the rules outside the timed part
    for _ in range(3):
        s = env.step(s, int(_random_actions(rng, np.asarray(s.obs.action_mask))[0]))
    if barrier is not None:
        barrier.wait()
    steps, i, cpu0, t0 = 0, seed, time.process_time(), time.perf_counter()
    s = episode(i)
    while time.perf_counter() - t0 < seconds:
        if bool(s.terminated) or bool(s.truncated):
            i += 1
            s = episode(i)
        s = env.step(s, int(_random_actions(rng, np.asarray(s.obs.action_mask))[0]))
        steps += 1
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    return {"steps": steps, "wall_s": wall, "cpu_s": cpu}


def c_process_counts(procs: list[int]) -> list[int]:
    """The `PhysicsEnv` runs to make, in order: one process is measured again after the others.
    On fresh GPU machines the first single-process run came out at under half the per-process
    rate of the 16-process run that followed it (63-69 against 142-163 steps/s), cause unknown."""
    return [*procs, 1] if 1 in procs and len(set(procs)) > 1 else list(procs)


def one_process_baseline(rows: list[dict]) -> float | None:
    """The one-core baseline: the faster of the one-process runs (the conservative ratio)."""
    return max((r["steps_per_s"] for r in rows if r.get("processes") == 1), default=None)


def c_intentional(kitchen: int, procs: list[int], seconds: float) -> list[dict]:
    """PhysicsEnv steps/s on 1 core and on n processes (one core each), CPU-only JAX."""
    env = {"JAX_PLATFORMS": "cpu", "XLA_FLAGS": "--xla_force_host_platform_device_count=1",
           "OMP_NUM_THREADS": "1"}  # fmt: skip
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)  # inherited by the spawned workers
    rows = []
    try:
        ctx = mp.get_context("spawn")
        ncores = os.cpu_count() or 1
        for k, n in enumerate(c_process_counts(procs)):
            n = min(n, ncores)
            barrier = ctx.Manager().Barrier(n)
            with ctx.Pool(n) as pool:
                res = pool.map(_physics_worker,
                               [(kitchen, i % ncores, seconds, i, barrier) for i in range(n)])  # fmt: skip
            per = [r["steps"] / r["wall_s"] for r in res]
            rows.append({"processes": n, "steps_per_s": float(sum(per)),
                         "per_process": [round(p, 1) for p in per],
                         "cpu_per_wall": float(sum(r["cpu_s"] for r in res) / max(r["wall_s"] for r in res)),
                         "after_the_others": k >= len(procs)})  # fmt: skip
            log(
                f"  PhysicsEnv processes={n:2d}: {rows[-1]['steps_per_s']:10.1f} intentional steps/s"
            )
    except Exception as e:  # noqa: BLE001
        rows.append({"error": short_error(e), "traceback": traceback.format_exc()[-1500:]})
        log(f"  PhysicsEnv: {rows[-1]['error'][:300]}")
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return rows


# ----------------------------------------------------------------------------- main


def _rows(part) -> list[dict]:
    """A part's rows; a part that failed as a whole (see `guarded`) reads as one error row."""
    return part if isinstance(part, list) else [{"error": part.get("error", "no rows")}]


def report(paths: list[str]) -> str:
    """Markdown tables of saved results (docs/performance.md is made from these)."""
    lines = []
    for path in paths:
        r = json.loads(Path(path).read_text())
        lines += [f"### {Path(path).name}: {r['machine']}", "", f"`{r['command']}`", ""]
        for key in ("c_physics", "c_physics_rest", "c_physics_moving"):
            if key in r:
                load = key.removeprefix("c_physics_") if key != "c_physics" else r["load"]
                lines += [f"C MuJoCo (`mujoco.rollout`), load={load}:", "",
                          "| sleeping | threads | physics steps/s |", "|---|---:|---:|"]  # fmt: skip
                lines += [f"| {x['sleep']} | {x['threads']} | {x['steps_per_s']:,.0f} |"
                          if "error" not in x else f"| - | - | {x['error'][:160]} |"
                          for x in _rows(r[key])]  # fmt: skip
                lines.append("")
        for impl, v in r.get("mjx_physics", {}).items():
            cap = (
                f", solver cap {v['solver_iterations_cap']}" if "solver_iterations_cap" in v else ""
            )
            lines += [f"MJX impl={impl}, load={r['load']}{cap}:", ""]
            if "skipped" in v or "error" in v:
                lines += [f"not measured: {v.get('skipped') or v.get('error')}", ""]
            lines += ["| batch | physics steps/s | ms per step | compile s | note |",
                      "|---:|---:|---:|---:|---|"]  # fmt: skip
            for x in sorted(v.get("rows", []), key=lambda x: x["batch"]):
                if "error" in x:
                    lines.append(f"| {x['batch']} | - | - | - | {x['error'][:160]} |")
                else:
                    lines.append(f"| {x['batch']} | {x['steps_per_s']:,.0f} | "
                                 f"{x['ms_per_step']:.2f} | {x['compile_s']:.0f} | |")  # fmt: skip
            lines.append("")
            prof = v.get("profile")
            if prof and "pieces_ms" in prof:
                lines += [f"Profile impl={impl}, batch {prof['batch']} (ms per batched call; "
                          f"whole step {prof.get('whole_step_ms', float('nan')):.2f} ms):", "",
                          "| piece | ms |", "|---|---:|"]  # fmt: skip
                lines += [f"| {k} | {t:.2f} |" for k, t in prof["pieces_ms"].items()]
                extra = {k: prof[k] for k in prof if k not in ("pieces_ms", "batch", "impl")}
                lines += ["", f"sizes: `{json.dumps(extra)}`", ""]
        for key in ("c_intentional",):
            if key in r:
                lines += ["PhysicsEnv (C backend), random valid helper:", "",
                          "| processes | intentional steps/s |", "|---:|---:|"]  # fmt: skip
                lines += [f"| {x['processes']} | {x['steps_per_s']:,.1f} |" if "error" not in x
                          else f"| - | {x['error'][:160]} |" for x in _rows(r[key])]  # fmt: skip
                lines.append("")
        for impl, v in r.get("mjx_intentional", {}).items():
            lines += [f"MjxBatch impl={impl}, random valid helper:", ""]
            if "skipped" in v or "error" in v:
                lines += [f"not measured: {v.get('skipped') or v.get('error')}", ""]
                continue
            lines += ["| batch | mode | intentional steps/s | vs lockstep | substeps/step | "
                      "first step s (compile) |", "|---:|---|---:|---:|---:|---:|"]  # fmt: skip
            for x in sorted(
                v["rows"],
                key=lambda x: (
                    x["batch"],
                    x.get("mode", ""),
                    x.get("protocol", ""),
                    x.get("every", 0),
                ),
            ):
                mode = ("lockstep" if x.get("mode") != "async"
                        else f"async, ticks {x['ticks']}, every {x.get('every', 1)}, "
                        f"{x.get('protocol', 'fixed')}")  # fmt: skip
                if "error" in x or "skipped" in x:
                    why = x.get("error") or x["skipped"]
                    lines.append(f"| {x['batch']} | {mode} | {why[:160]} | | | |")
                else:
                    rel = f"{x['vs_lockstep']:.2f}x" if x.get("vs_lockstep") else ""
                    lines.append(f"| {x['batch']} | {mode} | {x['steps_per_s']:,.1f} | {rel} | "
                                 f"{x['substeps_per_step']:.0f} | {x['first_step_s']:.0f} |")  # fmt: skip
            lines.append("")
        for impl, v in r.get("mjx_intentional", {}).items():
            for batch, pieces in v.get("async_pieces", {}).items():
                if "error" in pieces:
                    lines += [f"advance pieces, impl={impl}, batch {batch}: {pieces['error']}", ""]
                    continue
                lines += [f"advance pieces, impl={impl}, batch {batch} (ms per batched call):", "",
                          "| piece | ms |", "|---|---:|"]  # fmt: skip
                lines += [f"| {k} | {x['ms']:.2f} |" for k, x in pieces.items()] + [""]
        lines += [f"value {r['value']:,} {r['unit']}, baseline {r['baseline']}, ratio "
                  f"{r['ratio']}", ""]  # fmt: skip
    return "\n".join(lines)


def parse_ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="tiny sizes (a CPU check of the script)")
    p.add_argument("--kitchen", type=int, default=20)
    p.add_argument("--impls", default="jax,warp")
    p.add_argument("--batches", default="1,256,1024,4096,16384,32768")
    p.add_argument("--parts", default="physics,c,profile,intentional")
    p.add_argument("--load", default="moving", choices=["moving", "rest"])
    p.add_argument("--chunk", type=int, default=20, help="physics steps per jitted call")
    p.add_argument("--target-s", type=float, default=1.0, help="seconds per timed run")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--c-nstep", type=int, default=100, help="steps per C rollout")
    p.add_argument("--c-target-s", type=float, default=2.0, help="seconds per timed C run")
    p.add_argument("--profile-batch", type=int, default=4096)
    p.add_argument("--warp-iterations", type=int, default=P.WARP_SOLVER_ITERATIONS,
                   help="solver iteration cap of the Warp physics rows (the Warp kitchen's; "
                        "0: the scene's own, as measured before the cap)")  # fmt: skip
    p.add_argument("--int-batches", default="1,64,256,1024,4096")
    p.add_argument("--int-steps", type=int, default=10, help="intentional steps per timed run")
    p.add_argument("--int-procs", default="1,all")
    p.add_argument("--int-seconds", type=float, default=20.0)
    p.add_argument("--int-ticks", type=int, default=16,
                   help="also measure asynchronous MjxBatch.advance with this many substep "
                   "iterations per call (0: lockstep only)")  # fmt: skip
    p.add_argument("--int-modes", default="lockstep,async",
                   help="which MjxBatch modes to measure: lockstep (step), async (advance)")  # fmt: skip
    p.add_argument("--int-steady", action="store_true",
                   help="also measure async in steady state (the first --int-every value): the "
                   "batch runs until batch*steps steps are done, as a stream of episodes")  # fmt: skip
    p.add_argument("--int-no-fixed", action="store_true",
                   help="with --int-steady: skip async's fixed-work protocol (a short device call)")  # fmt: skip
    p.add_argument("--int-every", default="4",
                   help="comma-separated: advance begins/finishes sub-actions every N iterations")  # fmt: skip
    p.add_argument("--tag", default="", help="result file suffix: mjx_throughput_TAG.json")
    p.add_argument("--export-states", action="store_true",
                   help="record the kitchen's reset states (needs the physics backend) and exit")  # fmt: skip
    p.add_argument("--export-n", type=int, default=16)
    p.add_argument("--budget-s", type=float, default=540.0,
                   help="skip measurements not started within this many seconds (device limit)")  # fmt: skip
    p.add_argument("--physics-budget-s", type=float, default=float("inf"),
                   help="no MJX physics measurement starts after this many seconds")  # fmt: skip
    p.add_argument("--report", nargs="+", metavar="JSON", help="print tables of saved results")
    a = p.parse_args()
    try:
        int_every = parse_ints(a.int_every)
        parse_ints(a.int_batches)
    except ValueError:
        p.error("--int-every and --int-batches take comma-separated integers")
    modes = set(a.int_modes.split(","))
    if not modes <= {"lockstep", "async"}:
        p.error(f"--int-modes takes lockstep and/or async, got {a.int_modes!r}")
    if a.int_no_fixed and not a.int_steady:
        p.error("--int-no-fixed needs --int-steady (else no asynchronous protocol is left)")
    if a.repeats < 1 or a.int_ticks < 0 or min(int_every, default=1) < 1:
        p.error("--repeats and --int-every must be at least 1, --int-ticks at least 0")
    if a.warp_iterations < 0:
        p.error("--warp-iterations must be 0 (the scene's cap) or more")
    if a.report:
        print(report(a.report))
        return
    global DEADLINE
    DEADLINE = time.perf_counter() + a.budget_s
    signal.signal(signal.SIGTERM, _stop)  # `timeout` on the device: keep what was measured
    if a.export_states:
        log(f"saved {export_states(a.kitchen, a.export_n)}")
        return
    if a.quick:
        a.batches, a.chunk, a.target_s, a.repeats = "1,4", 2, 0.05, 1
        a.c_nstep, a.c_target_s, a.profile_batch = 10, 0.1, 4
        a.int_batches, a.int_steps, a.int_seconds, a.int_procs = "2", 1, 2.0, "1"
    import jax
    import mujoco

    from bench.common import emit
    from benchmark.jaxcache import enable_compilation_cache
    from benchmark.mjx.scene import load_scene

    enable_compilation_cache()

    parts = set(a.parts.split(","))
    impls = [i for i in a.impls.split(",") if i]
    batches = parse_ints(a.batches)
    ncores = os.cpu_count() or 1
    model, _ = load_scene(a.kitchen)
    st, sizes = None, {}
    if parts & {"physics", "c", "profile"}:  # the intentional part starts from episodes instead
        st = load_states(a.kitchen, a.load)
        sizes = contact_sizes(model, st, nstep=20 if a.quick else 100)
    log(f"kitchen {a.kitchen}: nq={model.nq} nv={model.nv} ngeom={model.ngeom} "
        f"states={len(st['qpos']) if st else 0} load={a.load} sizes={sizes}; "
        f"{jax.devices()[0].device_kind}")  # fmt: skip
    result: dict = {"kitchen": a.kitchen, "load": a.load, "sizes": sizes,
                    "model": {"nq": model.nq, "nv": model.nv, "ngeom": model.ngeom,
                              "nbody": model.nbody, "neq": model.neq,
                              "timestep": model.opt.timestep,
                              "solver_iterations": model.opt.iterations,
                              "ls_iterations": model.opt.ls_iterations},
                    "versions": {"mujoco": mujoco.__version__, "jax": jax.__version__},
                    # not in the command line, but they change what fits (Warp vs XLA memory)
                    "env": {k: os.environ[k] for k in ENV_RECORDED if k in os.environ}}  # fmt: skip
    try:
        import warp

        result["versions"]["warp"] = warp.__version__
    except Exception:  # noqa: BLE001
        result["versions"]["warp"] = None
    c_one = None
    if "c" in parts or "physics" in parts:  # the baseline runs whenever physics is measured
        log("C MuJoCo (mujoco.rollout):")
        threads = sorted({1, ncores})
        rows = guarded(
            result,
            "c_physics",
            lambda: c_physics(model, st, threads, a.c_nstep, a.c_target_s, a.repeats),
        )
        c_one = next(
            (r["steps_per_s"] for r in rows if r.get("sleep") and r.get("threads") == 1), None
        )
        other = "rest" if a.load == "moving" else "moving"
        log(f"C MuJoCo, load={other}:")
        guarded(result, "c_physics_" + other, lambda: c_physics(
            model, load_states(a.kitchen, other), threads, a.c_nstep, a.c_target_s, a.repeats
        ))  # fmt: skip
    if "physics" in parts:
        end, DEADLINE = DEADLINE, min(DEADLINE, T0 + a.physics_budget_s)
        result["mjx_physics"] = {}
        for impl in impls:
            log(f"MJX impl={impl}:")
            guarded(result["mjx_physics"], impl, lambda impl=impl: mjx_physics(
                model, st, impl, batches, a.chunk, a.target_s, a.repeats, sizes,
                a.profile_batch if "profile" in parts else -1, a.warp_iterations,
            ))  # fmt: skip
        DEADLINE = end
    int_one = None
    if "intentional" in parts:
        log("Intentional steps:")
        procs = [ncores if x == "all" else int(x) for x in a.int_procs.split(",")]
        rows = guarded(
            result, "c_intentional", lambda: c_intentional(a.kitchen, procs, a.int_seconds)
        )
        int_one = one_process_baseline(rows)
        result["mjx_intentional"] = {}
        for impl in impls:
            guarded(result["mjx_intentional"], impl, lambda impl=impl: mjx_intentional(
                a.kitchen, impl, parse_ints(a.int_batches), a.int_steps, a.repeats,
                a.int_ticks if "async" in modes else 0, int_every,
                "lockstep" in modes, a.int_steady, not a.int_no_fixed,
            ))  # fmt: skip
    best = max((r.get("steps_per_s", 0.0) for v in result.get("mjx_physics", {}).values()
                for r in v.get("rows", [])), default=0.0)  # fmt: skip
    best_int = max((r.get("steps_per_s", 0.0) for v in result.get("mjx_intentional", {}).values()
                    for r in v.get("rows", [])), default=0.0)  # fmt: skip
    result["intentional_ratio_vs_one_core"] = best_int / int_one if int_one and best_int else None
    result["goals"] = {"physics_steps_per_s": 1e6, "intentional_vs_one_core": 50}
    result["command"] = "python " + " ".join(shlex.quote(x) for x in sys.argv)
    result["elapsed_s"] = time.perf_counter() - T0
    name = "mjx_throughput" + (f"_{a.tag}" if a.tag else "")
    result = json.loads(json.dumps(result, default=float))
    if "mjx_physics" in result or "c_physics" in result:
        emit(name, "MJX physics steps per second, best over implementations and batch sizes",
             round(best, 1), "physics steps/s", round(c_one, 1) if c_one else None,
             baseline_what="C MuJoCo mujoco.rollout, 1 thread, sleeping enabled, same model and "
             "states", **result)  # fmt: skip
    else:
        emit(name, "MJX intentional steps per second, best over implementations and batch sizes",
             round(best_int, 1), "intentional steps/s", round(int_one, 1) if int_one else None,
             baseline_what="PhysicsEnv (C MuJoCo backend), one process pinned to one core, "
             "random valid helper", **result)  # fmt: skip


if __name__ == "__main__":
    main()
