"""Episode manifests: the versioned, pinned list of evaluation episodes (SPEC 9).

A manifest is a plain JSON file (`benchmark/manifests/test_v1.json` is the official one):

    {"schema_version": 1, "name": "test_v1", "generator_version": 1,
     "kitchen_digests": {"20": "<sha256>", ...}, "seeds": [0, 1, 2, 3, 4],
     "episodes": [{"index": 0, "kitchen": 20, "task": "MakeBreakfast", "capability_type": "height",
                   "seed": 0, "min_steps": 7, "min_steps_exact": true, "episode": {...}}, ...]}

Each entry's `episode` is the full `Episode` record (placement, goals, necessity, start poses), so an
episode's content never depends on reset count, process count or backend. `min_steps` is d_i from
`benchmark.world.search`. Runs record the manifest's sha256 (`manifest_hash`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from benchmark import config
from benchmark.kitchens import GENERATOR_VERSION, TEST_KITCHENS, load_kitchen
from benchmark.world.episodes import Episode

SCHEMA_VERSION = 1
MANIFEST_DIR = Path(__file__).resolve().parent / "manifests"
OFFICIAL = MANIFEST_DIR / "test_v1.json"


def official_manifest(protocol: str = "v1") -> Path:
    """The official manifest file of a protocol."""
    from benchmark.world.protocol import get_protocol

    return MANIFEST_DIR / get_protocol(protocol).manifest


DEFAULT_SEEDS = 3


class ManifestError(ValueError):
    """A manifest that cannot be used (missing, malformed, stale or too few seeds)."""


def episode_seed(entry: dict[str, Any]) -> int:
    """A stable per-episode seed for stochastic agents (independent of order and processes)."""
    key = f"{entry['kitchen']}|{entry['task']}|{entry['capability_type']}|{entry['seed']}"
    return int.from_bytes(hashlib.sha256(key.encode()).digest()[:4], "little")


def file_hash(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def build_manifest(
    name: str = "test_v1",
    kitchens: Iterable[int] = TEST_KITCHENS,
    seeds: Iterable[int] = range(5),
    progress: Callable[[int, int], None] | None = None,
    protocol: str = "v1",
    workers: int = 1,
    beam: int | None = None,
) -> dict[str, Any]:
    """Generate the test episodes of every (kitchen, test pair, seed) and their d_i (and, in
    protocol v2, d*_i and the step limit d*_i + slack). `workers` threads search at once;
    `beam` bounds each search's frontier (default `search.DEFAULT_BEAM`)."""
    import dataclasses
    import functools

    from benchmark.world.env import SmartHelpEnv
    from benchmark.world.protocol import get_protocol, make_test_episode
    from benchmark.world.search import DEFAULT_BEAM
    from benchmark.world.search import min_steps_many as search

    min_steps_many = functools.partial(search, workers=workers, beam=beam or DEFAULT_BEAM)
    proto = get_protocol(protocol)
    kitchens, seeds = list(kitchens), list(seeds)
    env = SmartHelpEnv(kitchens, proto.env_config())
    keys = [(k, t, c, s) for s in seeds for k in kitchens for t, c in config.TEST_PAIRS]
    stages = 2 if proto.slack is None else 3
    episodes: list[Episode] = []
    for i, (k, t, c, s) in enumerate(keys):
        episodes.append(make_test_episode(env, k, t, c, s, protocol=proto.rules))
        if progress:
            progress(i + 1, stages * len(keys))
    results = min_steps_many(env, episodes)
    if progress:
        progress(2 * len(keys), stages * len(keys))
    necessary = None
    if proto.slack is not None:
        necessary = min_steps_many(env, episodes, necessary_only=True)
        episodes = [
            dataclasses.replace(ep, max_steps=proto.step_limit(r.steps))
            for ep, r in zip(episodes, necessary, strict=True)
        ]
        if progress:
            progress(3 * len(keys), 3 * len(keys))
    entries = []
    for i, ((k, t, c, s), ep, r) in enumerate(zip(keys, episodes, results, strict=True)):
        entry = {
            "index": i, "kitchen": k, "task": t, "capability_type": c, "seed": s,
            "min_steps": r.steps, "min_steps_exact": r.exact,
        }  # fmt: skip
        if necessary is not None:
            entry["min_steps_necessary"] = necessary[i].steps
            entry["min_steps_necessary_exact"] = necessary[i].exact
        entry["episode"] = ep.to_json()
        entries.append(entry)
    out = {
        "schema_version": SCHEMA_VERSION,
        "name": name,
        "generator_version": GENERATOR_VERSION,
        "kitchen_digests": {str(k): env.kitchen(k).digest() for k in kitchens},
        "seeds": seeds,
        "pairs": [list(p) for p in config.TEST_PAIRS],
        "episodes": entries,
    }
    if protocol != "v1":  # the v1 manifest's bytes stay as they were
        out["protocol"] = protocol
    return out


def write_manifest(manifest: dict[str, Any], path: Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(manifest, separators=(",", ":"), sort_keys=True) + "\n")
    tmp.replace(path)


def load_manifest(path: Path | str | None = None, check_kitchens: bool = True) -> dict[str, Any]:
    """Read and validate a manifest (default: the official one)."""
    path = Path(path) if path else OFFICIAL
    if not path.is_file():
        raise ManifestError(f"manifest {path} does not exist")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ManifestError(f"manifest {path} is not valid JSON: {e}") from None
    if data.get("schema_version") != SCHEMA_VERSION:
        raise ManifestError(
            f"manifest {path} has schema version {data.get('schema_version')!r}; "
            f"this benchmark reads version {SCHEMA_VERSION}"
        )
    if check_kitchens:
        for kid, digest in data["kitchen_digests"].items():
            if load_kitchen(int(kid)).digest() != digest:
                raise ManifestError(
                    f"kitchen {kid} no longer matches manifest {path.name} (the kitchen generator "
                    "changed); rebuild it with `benchmark episodes build`"
                )
    data.setdefault("protocol", "v1")
    data["hash"] = file_hash(path)
    data["path"] = str(path)
    return data


def select(
    manifest: dict[str, Any], seeds: int = DEFAULT_SEEDS, kitchens: Iterable[int] | None = None
) -> list[dict[str, Any]]:
    """The manifest entries of the first `seeds` seeds (and the given kitchens), in manifest order."""
    available = list(manifest["seeds"])
    if not 1 <= seeds <= len(available):
        raise ManifestError(
            f"--seeds {seeds} is out of range: manifest {manifest['name']} has seeds "
            f"{available[0]}..{available[-1]} (1..{len(available)} seeds)"
        )
    chosen = set(available[:seeds])
    ks = None if kitchens is None else {int(k) for k in kitchens}
    if ks is not None:
        known = {int(k) for k in manifest["kitchen_digests"]}
        if not ks <= known:
            raise ManifestError(
                f"kitchens {sorted(ks - known)} are not in manifest {manifest['name']}; "
                f"it covers {sorted(known)}"
            )
    return [
        e
        for e in manifest["episodes"]
        if e["seed"] in chosen and (ks is None or e["kitchen"] in ks)
    ]


def code_fingerprint() -> str:
    """sha256 of the sources that define episodes and d_i (rules, sampling, search, config)."""
    root = Path(__file__).resolve().parent
    files = sorted((root / "world").glob("*.py")) + [root / "catalogue.py", root / "config.py"]
    h = hashlib.sha256(f"gen{GENERATOR_VERSION}|schema{SCHEMA_VERSION}".encode())
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def cache_dir() -> Path:
    import os

    root = os.environ.get("SMART_HELP_CACHE") or "~/.cache/smart-help-bench"
    return Path(root).expanduser() / "manifests"


def protocol_manifest(
    kitchens: Iterable[int],
    seeds: int = DEFAULT_SEEDS,
    progress: Callable[[int, int], None] | None = None,
    protocol: str = "v1",
) -> dict[str, Any]:
    """The protocol's episodes (14 test pairs, redraws, d_i) for any kitchens, e.g. the train ones.

    Built once and cached on disk, keyed by the kitchens, the seeds and a fingerprint of the code
    that defines episodes, so a cached manifest is never stale.
    """
    ks = sorted({int(k) for k in kitchens})
    key = f"{ks}|{seeds}|{code_fingerprint()}" + ("" if protocol == "v1" else f"|{protocol}")
    key = hashlib.sha256(key.encode()).hexdigest()[:20]
    path = cache_dir() / f"protocol-{key}.json"
    if not path.is_file():
        label = ",".join(map(str, ks)) if len(ks) <= 6 else f"{ks[0]}-{ks[-1]} ({len(ks)} kitchens)"
        tag = "" if protocol == "v1" else f"{protocol}:"
        data = build_manifest(f"protocol[{tag}{label}]", ks, range(seeds), progress, protocol)
        write_manifest(data, path)
    return load_manifest(path)


def episode_of(entry: dict[str, Any]) -> Episode:
    return Episode.from_json(entry["episode"])


def main(argv: list[str] | None = None) -> None:
    """`python -m benchmark.manifest --protocol v2 --out benchmark/manifests/test_v2.json`: build
    an official manifest (the CLI's `benchmark episodes build` does the same with a progress bar)."""
    import argparse
    import time

    ap = argparse.ArgumentParser(description="build a protocol's test-episode manifest")
    ap.add_argument("--protocol", default="v1")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first..first+seeds-1")
    ap.add_argument("--kitchens", default="20-29")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--beam", type=int, default=None)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    lo, _, hi = args.kitchens.partition("-")
    kitchens = range(int(lo), int(hi or lo) + 1)
    t0 = time.perf_counter()
    last = [0.0]

    def progress(done: int, total: int) -> None:
        if time.perf_counter() - last[0] > 30 or done == total:
            last[0] = time.perf_counter()
            print(f"{done}/{total} after {last[0] - t0:.0f} s", flush=True)

    name = Path(args.out).stem
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    data = build_manifest(name, kitchens, seeds, progress, args.protocol, args.workers, args.beam)
    write_manifest(data, Path(args.out))
    inexact = sum(not e["min_steps_exact"] or not e.get("min_steps_necessary_exact", True)
                  for e in data["episodes"])  # fmt: skip
    print(f"wrote {args.out}: {len(data['episodes'])} episodes, {inexact} with an inexact search, "
          f"{time.perf_counter() - t0:.0f} s")  # fmt: skip


if __name__ == "__main__":
    main()
