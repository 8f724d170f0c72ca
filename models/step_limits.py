"""Per-episode step limits of a protocol-v2 PPO training pool (docs/training.md).

A v2 test episode's step limit is d*_i + slack (`benchmark.world.protocol`), d*_i found by a
necessary-only search that costs ~5 s per episode on one CPU core: ~11 h for an 8,192-episode
pool. Training pools stand in for d*_i with the length of `oracle_necessary` (the kernel-exact
oracle that helps with exactly the necessary goals; 452 s for 8,192 episodes in 2 worker
processes), which equals d*_i in most
episodes (23 of 24 training episodes checked; `bench/protocol_sweep.py` makes the same stand-in).
Where the oracle does not finish in 30 steps the limit stays 30.

The limits are data: `python -m models.step_limits --size 2048 --out F` writes a JSON file that a
policy config names (`"step_limits": "..."`, path relative to the config's directory); it records
the pool (size, seed, kitchens, protocol, a digest of the episodes), and `read_limits` refuses a
file that was made for another pool.

    python -m models.step_limits --size 2048 --seed 0 --workers 2 \
        --out models/configs/policy/step_limits_v2_2048.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any


def pool_digest(episodes: list[Any]) -> str:
    """blake2b of the pool's episodes (their JSON), so limits cannot be read for another pool."""
    h = hashlib.blake2b(digest_size=16)
    for ep in episodes:
        h.update(json.dumps(ep.to_json(), sort_keys=True).encode())
    return h.hexdigest()


_WORKER: dict[str, Any] = {}


def _init_worker(kitchens: list[int], size: int, seed: int, protocol: str) -> None:
    """Build the env, the pool and the oracle once per worker process (compiles once)."""
    from agents import make_agent
    from benchmark.world.env import SmartHelpEnv
    from benchmark.world.protocol import get_protocol
    from models.ppo import pool_episodes

    proto = get_protocol(protocol)
    env = SmartHelpEnv(kitchens, proto.env_config())
    _WORKER.update(
        env=env,
        episodes=pool_episodes(env.kitchens, size, seed, proto.rules),
        agent=make_agent("oracle_necessary"),
    )


def _chunk(idx: list[int]) -> list[tuple[int, bool]]:
    """(oracle length, finished) of the pool episodes `idx` (in a worker process)."""
    from benchmark.episode import play_episode

    out = []
    for i in idx:
        played = play_episode(_WORKER["env"], _WORKER["agent"], _WORKER["episodes"][i], i)
        out.append((int(played.state.world.step), bool(played.state.terminated)))
    return out


def oracle_limits(
    kitchens: list[int],
    size: int,
    seed: int = 0,
    protocol: str = "v2",
    workers: int = 1,
    progress: bool = True,
) -> dict[str, Any]:
    """The step-limit record of the pool (`pool_episodes(kitchens, size, seed)` under
    `protocol`): limit = min(30, oracle length + the protocol's slack), 30 where the oracle fails."""
    from benchmark.world.env import SmartHelpEnv
    from benchmark.world.protocol import get_protocol
    from models.ppo import pool_episodes

    proto = get_protocol(protocol)
    if proto.slack is None:
        raise ValueError(f"protocol {protocol} has a fixed step limit: no limits file is needed")
    env = SmartHelpEnv(kitchens, proto.env_config())
    digest = pool_digest(pool_episodes(env.kitchens, size, seed, proto.rules))
    n_chunks = min(size, max(1, workers) * 16)
    chunks = [list(range(c, size, n_chunks)) for c in range(n_chunks)]
    results: dict[int, tuple[int, bool]] = {}
    t0 = time.perf_counter()
    with ProcessPoolExecutor(
        max(1, workers), get_context("spawn"), _init_worker, (kitchens, size, seed, protocol)
    ) as ex:
        futures = [ex.submit(_chunk, c) for c in chunks]
        for done, (fut, idx) in enumerate(zip(futures, chunks, strict=True), 1):
            results.update(zip(idx, fut.result(), strict=True))
            if progress:
                print(
                    f"{done}/{n_chunks} chunks, {time.perf_counter() - t0:.0f} s", file=sys.stderr
                )
    lengths = [results[i][0] for i in range(size)]
    finished = [results[i][1] for i in range(size)]
    limits = [proto.step_limit(n if ok else None) for n, ok in zip(lengths, finished, strict=True)]
    return {
        "protocol": protocol, "size": size, "seed": seed, "kitchens": kitchens,
        "slack": proto.slack, "pool_digest": digest, "stand_in": "oracle_necessary length",
        "oracle_length": lengths, "oracle_finished": finished, "max_steps": limits,
        "seconds": round(time.perf_counter() - t0, 1),
    }  # fmt: skip


def read_limits(
    path: str | Path,
    kitchens: list[int],
    size: int,
    seed: int,
    protocol: str,
    episodes: list[Any] | None = None,
) -> list[int]:
    """The `max_steps` list of a limits file, checked against the pool it is read for (and, given
    the pool's `episodes`, against their digest: a changed episode sampler is caught)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(
            f"step-limits file {path} not found (make it with python -m models.step_limits)"
        )
    rec = json.loads(path.read_text())
    want = {"protocol": protocol, "size": size, "seed": seed, "kitchens": list(kitchens)}
    got = {k: rec.get(k) for k in want}
    if got != want:
        raise ValueError(f"step-limits file {path} was made for the pool {got}, not {want}")
    if episodes is not None and rec.get("pool_digest") != pool_digest(episodes):
        raise ValueError(
            f"step-limits file {path} was made for other episodes (pool digest differs): "
            "remake it with python -m models.step_limits"
        )
    return [int(m) for m in rec["max_steps"]]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=2048, help="pool episodes")
    ap.add_argument("--seed", type=int, default=0, help="the pool's seed (the config's seed)")
    ap.add_argument("--kitchens", default="0-19", help="training kitchens, e.g. 0-19")
    ap.add_argument("--protocol", default="v2")
    ap.add_argument("--workers", type=int, default=1, help="processes")
    ap.add_argument("--out", required=True, help="the JSON file to write")
    a = ap.parse_args(argv)
    from models.ppo import parse_kitchens

    try:
        rec = oracle_limits(parse_kitchens(a.kitchens), a.size, a.seed, a.protocol, a.workers)
    except ValueError as e:
        sys.exit(f"error: {e}")
    Path(a.out).write_text(json.dumps(rec) + "\n")
    n = len(rec["max_steps"])
    print(f"wrote {a.out}: {n} limits, mean {sum(rec['max_steps']) / n:.1f}, "
          f"oracle finished {sum(rec['oracle_finished'])}/{n}, {rec['seconds']} s")  # fmt: skip


if __name__ == "__main__":
    main()
