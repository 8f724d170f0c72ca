"""`benchmark train policy`: train a helping-policy variant from its config file (models/train_policy).

    benchmark train policy --config models/configs/policy/ours.json
    benchmark train policy --config models/configs/policy/end2end_lambda0.json --n-envs 16 \
        --updates-scale 0.02 --out /tmp/policy          # a tiny CPU smoke run
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from benchmark.app.common import DevicesOpt, err, fail, setup

app = typer.Typer()  # merged into the `train` group by benchmark.app.cli


@app.command("policy")
def train_policy_cmd(
    config: Annotated[
        Path,
        typer.Option("--config", "-c", help="variant config, e.g. models/configs/policy/ours.json"),
    ],
    out: Annotated[
        Path, typer.Option("--out", help="output root; the run goes to OUT/<name>/")
    ] = Path("results/policy"),
    resume: Annotated[
        bool,
        typer.Option("--resume/--restart", help="continue from OUT/<name>/state.msgpack if there"),
    ] = True,
    n_envs: Annotated[
        int | None, typer.Option("--n-envs", min=1, help="override the parallel envs")
    ] = None,
    updates_scale: Annotated[
        float,
        typer.Option("--updates-scale", min=1e-6, help="multiply every phase's number of updates"),
    ] = 1.0,
    checkpoint: Annotated[
        Path | None,
        typer.Option("--checkpoint", help="also copy the final policy checkpoint to this path"),
    ] = None,
    max_minutes: Annotated[
        float | None,
        typer.Option("--max-minutes", min=0.01, help="cap the training wall-clock of this run"),
    ] = None,
    progress: Annotated[
        bool, typer.Option("--progress/--no-progress", help="show a progress bar")
    ] = True,
    devices: DevicesOpt = None,
    seed: Annotated[
        int | None,
        typer.Option("--seed", min=0, help="training seed (replicas; default: the config's)"),
    ] = None,
) -> None:
    """Train one helping-policy variant (PPO on the training kitchens; phases from the config)."""
    setup()
    from benchmark.sharding import initialize_distributed
    from models.train_policy import ConfigError, train

    initialize_distributed()  # with SMART_HELP_DISTRIBUTED=1: one process per host

    try:
        path = train(
            config, out, resume=resume, n_envs=n_envs, updates_scale=updates_scale,
            checkpoint=checkpoint, max_minutes=max_minutes, progress=progress,
            log=lambda m: err.print(m, highlight=False), devices=devices, seed=seed,
        )  # fmt: skip
    except ConfigError as e:
        fail(str(e))
    except ValueError as e:  # e.g. a missing opponent-model checkpoint
        fail(str(e))
    err.print(f"wrote {path}", highlight=False)
