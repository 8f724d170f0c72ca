"""How protocol v2's person and observation settings separate helpers (docs/protocol.md).

    python bench/protocol_sweep.py --kitchens 20-29 --seeds 0 --variants base,nospur,nodrop

For each variant of the v2 settings (the chosen ones, `base`, and each with one part switched
off), the 14 test pairs' episodes are drawn as the v2 manifest draws them (`make_test_episode`
with that person) and scored on the kernel with rule-based helpers (the oracle, the reactive
floor, random, wait). No d*_i search is made: the step limit is stood in for by the oracle's own
length + slack (the oracle's length equals d*_i in most episodes), so the sweep is cheap; the
manifest then sets the real limit. Variants run in parallel processes. The last line is the JSON
result (metric: the reactive helper's SR on the chosen settings; baseline: the oracle's).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.lib.results import emit  # noqa: E402

VARIANTS = {  # name -> overrides of the chosen v2 settings
    "base": {},
    "nospur": {"spurious": 0.0},
    "nodrop": {"dropout": 0.0, "walk_dropout": 0.0},
    "nomove": {"move_on": 0.0},
    "nopause": {"pause": (0, 0)},
    "v1": {"v1": True},
}
AGENTS = ("oracle_necessary", "reactive", "reactive_copy", "random", "wait")
SLACKS = (None, 4, 6, 8)


def run_variant(name: str, kitchens: list[int], seeds: list[int], agents: tuple[str, ...]) -> dict:
    import numpy as np

    from agents import make_agent
    from benchmark import config
    from benchmark.episode import play_episode
    from benchmark.manifest import episode_seed
    from benchmark.world import person as P
    from benchmark.world.env import SmartHelpEnv
    from benchmark.world.protocol import PROTOCOLS, Protocol, make_test_episode, step_limit

    over = dict(VARIANTS[name])
    if over.pop("v1", False):
        proto = PROTOCOLS["v1"]
    else:
        settings = {
            "pause": config.V2_PAUSE, "move_on": config.V2_MOVE_ON,
            "spurious": config.V2_SPURIOUS, "dropout": config.V2_DROPOUT,
            "walk_dropout": config.V2_WALK_DROPOUT, **over,
        }  # fmt: skip
        person = P.HesitantPerson(settings["pause"], settings["move_on"], settings["spurious"])
        P.PERSON_MODELS[f"sweep_{name}"] = person
        proto = Protocol(
            name, "-", rules=2, person=f"sweep_{name}", main_dropout=settings["dropout"],
            walk_dropout=settings["walk_dropout"], slack=config.V2_SLACK,
        )  # fmt: skip
    env = SmartHelpEnv(kitchens, proto.env_config())
    t0 = time.perf_counter()
    keys = [(k, t, c, s) for s in seeds for k in kitchens for t, c in config.TEST_PAIRS]
    episodes = [make_test_episode(env, k, t, c, s, protocol=proto.rules) for k, t, c, s in keys]
    runs: dict[str, list[dict]] = {}
    for spec in agents:
        agent = make_agent(spec)
        rows = []
        for (k, t, c, s), ep in zip(keys, episodes, strict=True):
            entry = {"kitchen": k, "task": t, "capability_type": c, "seed": s}
            played = play_episode(env, agent, ep, episode_seed(entry))
            info = {key: np.asarray(v) for key, v in played.state.info.items()}
            rows.append({
                "task": t, "ok": bool(played.state.terminated),
                "length": int(played.state.world.step), "h": int(info["helper_goals"]),
                "hn": int(info["helper_necessary_goals"]), "need": int(info["n_necessary"]),
                "pf": played.main_failures, "php": int(info["helper_proactive_goals"]),
            })  # fmt: skip
        runs[spec] = rows
    oracle = runs.get("oracle_necessary")
    out: dict = {"episodes": len(keys), "seconds": round(time.perf_counter() - t0, 1)}
    for spec, rows in runs.items():
        row: dict = {}
        for slack in SLACKS:
            if slack is None or oracle is None:
                limits = [config.MAX_STEPS] * len(rows)
            else:
                limits = [step_limit(o["length"] if o["ok"] else None, slack) for o in oracle]
            sr = [r["ok"] and r["length"] <= lim for r, lim in zip(rows, limits, strict=True)]
            hn = [s * r["hn"] / r["h"] if r["h"] else 0.0 for s, r in zip(sr, rows, strict=True)]
            key = "limit30" if slack is None else f"oracle+{slack}"
            row[key] = {"SR": round(float(np.mean(sr)), 3), "HN": round(float(np.mean(hn)), 3)}
        row["PF"] = round(float(np.mean([r["pf"] for r in rows])), 2)
        need = [r for r in rows if r["need"]]
        row["PHR"] = round(float(np.mean([r["php"] / r["need"] for r in need])), 3)
        row["EL"] = round(float(np.mean([r["length"] for r in rows])), 1)
        out[spec] = row
    return out


def _worker(args):
    return args[0], run_variant(*args)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kitchens", default="20-29")
    ap.add_argument("--seeds", default="0", help="comma-separated seeds")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--agents", default=",".join(AGENTS))
    args = ap.parse_args(argv)
    lo, _, hi = args.kitchens.partition("-")
    kitchens = list(range(int(lo), int(hi or lo) + 1))
    seeds = [int(s) for s in args.seeds.split(",")]
    names = [v for v in args.variants.split(",") if v]
    unknown = [v for v in names if v not in VARIANTS]
    if unknown:
        raise SystemExit(f"error: unknown variant(s) {unknown}; choose from {', '.join(VARIANTS)}")
    agents = tuple(a for a in args.agents.split(",") if a)
    jobs = [(n, kitchens, seeds, agents) for n in names]
    with mp.get_context("spawn").Pool(min(len(jobs), mp.cpu_count())) as pool:
        results = dict(pool.imap_unordered(_worker, jobs))
    for name in names:
        r = results[name]
        line = {a: r[a]["oracle+6"] for a in agents if a in r}
        print(f"{name:8s} {json.dumps(line)}", flush=True)
    base = results.get("base", next(iter(results.values())))
    value = base.get("reactive", {}).get("oracle+6", {}).get("SR")
    baseline = base.get("oracle_necessary", {}).get("oracle+6", {}).get("SR")
    emit(
        "protocol_sweep", "reactive_sr_v2_at_oracle_plus_6", value, "SR", baseline,
        command="python bench/protocol_sweep.py " + " ".join(argv or sys.argv[1:]),
        variants=results,
    )  # fmt: skip


if __name__ == "__main__":
    main()
