"""`benchmark train opponent` and `benchmark eval opponent` (issue 5 parts 3-4; docs/opponent.md).

`train_app` and `eval_app` are merged into the `train` and `eval` groups by `benchmark.app.cli`.
Heavy imports happen inside the commands so `benchmark --help` stays fast.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from benchmark.app.common import DevicesOpt, console, err, fail, setup

train_app = typer.Typer()  # train opponent
eval_app = typer.Typer()  # eval opponent

DEFAULT_TRAIN_OUT = Path("results/opponent_train")
DEFAULT_EVAL_OUT = Path("results/opponent_eval")


def _load_or_build(path: Path | None, n: int, kitchens, seed: int, label: str, protocol: str):
    """A dataset from `path` (made under `protocol`), or built on the kernel with a progress bar."""
    from models.dataset import Dataset, DatasetSchemaError, build_dataset

    if path is not None:
        try:
            ds = Dataset.load(path)
        except (OSError, DatasetSchemaError) as e:
            fail(str(e))
        made = ds.header.get("protocol", "v1")
        if made != protocol:
            fail(f"{path} was made under protocol {made}; the config trains on {protocol}")
        return ds
    with Progress(
        TextColumn(f"[bold]{label} dataset"), BarColumn(), MofNCompleteColumn(),
        TimeElapsedColumn(), console=err,
    ) as p:  # fmt: skip
        task = p.add_task("windows", total=n)
        return build_dataset(
            n, kitchens, seed, protocol=protocol,
            progress=lambda d, t, task=task: p.update(task, completed=d, total=t),
        )  # fmt: skip


@train_app.command("opponent")
def train_opponent(
    config: Annotated[
        Path | None, typer.Option(help="hyperparameters (default models/configs/opponent.json)")
    ] = None,
    out: Annotated[Path, typer.Option(help="run directory (state, metrics, checkpoint)")] = (
        DEFAULT_TRAIN_OUT
    ),
    train_data: Annotated[
        Path | None, typer.Option(help="training dataset .npz (default: build from the config)")
    ] = None,
    val_data: Annotated[
        Path | None, typer.Option(help="held-out dataset .npz (default: build kitchens 20-29)")
    ] = None,
    epochs: Annotated[int | None, typer.Option(help="override the config's epochs")] = None,
    train_windows: Annotated[
        int | None, typer.Option(help="override the config's training-set size")
    ] = None,
    resume: Annotated[bool, typer.Option(help="continue from OUT/state.msgpack")] = False,
    val: Annotated[bool, typer.Option(help="log held-out metrics after every epoch")] = True,
    install: Annotated[
        Path | None,
        typer.Option(
            help="also copy the final checkpoint here (e.g. models/checkpoints/opponent_v1.msgpack)"
        ),
    ] = None,
    devices: DevicesOpt = None,
) -> None:
    """Train the opponent model on the trajectory dataset (training kitchens 0-19)."""
    import dataclasses

    from benchmark.kitchens import TEST_KITCHENS, TRAIN_KITCHENS
    from benchmark.sharding import initialize_distributed
    from models.train_opponent import TrainConfig, train

    setup()
    initialize_distributed()  # with SMART_HELP_DISTRIBUTED=1: one process per host
    try:
        tc = TrainConfig.load(config)
    except ValueError as e:
        fail(str(e))
    if epochs is not None:
        if epochs < 1:
            fail(f"--epochs must be >= 1, got {epochs}")
        tc = dataclasses.replace(tc, epochs=epochs)
    if train_windows is not None:
        if train_windows < tc.batch_size:
            fail(f"--train-windows must be >= the batch size {tc.batch_size}")
        tc = dataclasses.replace(tc, train_windows=train_windows)
    if (out / "state.msgpack").exists() and not resume:
        fail(f"{out} holds a training run; pass --resume to continue it or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(tc.to_dict(), indent=2) + "\n")
    t0 = time.perf_counter()
    train_ds = _load_or_build(
        train_data, tc.train_windows, TRAIN_KITCHENS, tc.train_seed, "train", tc.protocol
    )
    if train_ds.header.get("split") == "val":
        fail("the training dataset comes from the held-out kitchens 20-29")
    val_ds = None
    if val:
        val_ds = _load_or_build(
            val_data, tc.val_windows, TEST_KITCHENS, tc.val_seed, "held-out", tc.protocol
        )
        from models.dataset import assert_disjoint

        try:
            assert_disjoint(train_ds, val_ds)
        except AssertionError as e:
            fail(str(e))
    console.print(
        f"datasets ready in {time.perf_counter() - t0:.1f} s: {train_ds.n_windows:,} training "
        f"windows" + (f", {val_ds.n_windows:,} held-out" if val_ds is not None else ""),
        highlight=False,
    )
    with Progress(
        TextColumn("[bold]train"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(), TimeRemainingColumn(), console=err,
    ) as p:  # fmt: skip
        task = p.add_task("steps", total=None, info="")

        def progress(m: dict) -> None:
            p.update(
                task, completed=m["step"], total=m["total_steps"],
                info=f"epoch {m['epoch']} loss {m['loss']:.3f} kind acc {m['kind_acc']:.2f}",
            )  # fmt: skip

        try:
            meta = train(tc, train_ds, out, val_ds, resume=resume, progress=progress,
                         log=lambda s: p.console.print(s, highlight=False),
                         devices=devices)  # fmt: skip
        except ValueError as e:
            fail(str(e))
    ckpt = out / "opponent.msgpack"
    console.print(
        f"trained {meta['steps']} steps in {meta['train_wall_seconds']:.0f} s on "
        f"{meta['device']}; wrote {ckpt}, {out / 'metrics.jsonl'}",
        highlight=False,
    )
    if install is not None:
        install.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ckpt, install)
        console.print(f"installed {install}", highlight=False)


def _summary_table(rows: dict[str, dict], title: str) -> Table:
    from models.train_opponent import SUMMARY_KEYS

    table = Table(title=title)
    table.add_column("metric")
    for name in rows:
        table.add_column(name, justify="right")
    keys = (
        *SUMMARY_KEYS,
        "goal_kind_accuracy_seen",
        "unknown_accuracy",
        "goal_kind_balanced_accuracy",
    )
    for k in keys:
        cells = []
        for r in rows.values():
            v = r.get(k)
            cells.append("-" if v is None else f"{v:.3f}")
        table.add_row(k, *cells)
    return table


@eval_app.command("opponent")
def eval_opponent(
    checkpoint: Annotated[
        Path | None, typer.Option(help="checkpoint (default: the committed opponent_v1.msgpack)")
    ] = None,
    out: Annotated[Path, typer.Option(help="writes summary.json and confusion.png here")] = (
        DEFAULT_EVAL_OUT
    ),
    data: Annotated[
        Path | None,
        typer.Option(help="held-out dataset .npz (default: build kitchens 20-29, seed 1)"),
    ] = None,
    n: Annotated[int, typer.Option(help="held-out windows to build when no --data")] = 20_000,
    seed: Annotated[int, typer.Option(help="seed of the held-out dataset")] = 1,
    plot: Annotated[
        bool, typer.Option(help="save the confusion matrix PNG (needs matplotlib)")
    ] = True,
    predictors: Annotated[
        bool, typer.Option(help="also score the goal predictors (om, bip) through their protocol")
    ] = True,
    predictor_episodes: Annotated[
        int, typer.Option(help="episodes (from the start of the dataset) for the predictors")
    ] = 100,
    protocol: Annotated[
        str | None,
        typer.Option(help="v1|v2: the held-out dataset's person (default: the checkpoint's own)"),
    ] = None,
) -> None:
    """Evaluate the opponent model on the held-out kitchens 20-29 (accuracies, capability error,
    confusion matrix)."""
    from benchmark.kitchens import TEST_KITCHENS
    from benchmark.world.protocol import get_protocol
    from models.checkpoint import DEFAULT_CHECKPOINT, read_opponent
    from models.opponent import OpponentModel
    from models.train_opponent import evaluate, save_confusion_png

    setup()
    if n < 1:
        fail(f"--n must be >= 1, got {n}")
    try:
        cfg, params, meta = read_opponent(checkpoint)
    except ValueError as e:
        fail(str(e))
    protocol = protocol or meta.get("train_config", {}).get("protocol", "v1")
    try:
        get_protocol(protocol)
    except ValueError as e:
        fail(f"--protocol: {e}")
    ds = _load_or_build(data, n, TEST_KITCHENS, seed, "held-out", protocol)
    if ds.header.get("split") == "train":
        fail("the evaluation dataset comes from the training kitchens 0-19; use held-out 20-29")
    t0 = time.perf_counter()
    summary, conf = evaluate(OpponentModel(cfg), params, ds)
    seconds = time.perf_counter() - t0
    ckpt = str(checkpoint or DEFAULT_CHECKPOINT)
    result = {
        **{k: v for k, v in summary.items()},
        "confusion_matrix": conf.tolist(),
        "checkpoint": ckpt,
        "dataset": {
            k: ds.header.get(k) for k in ("split", "protocol", "kitchens", "seed", "n_windows")
        },
        "eval_seconds": round(seconds, 2),
        "bip": {"available": False, "reason": "not run (--no-predictors)"},
        "predictors": {},
    }
    if predictors:
        result["predictors"] = _eval_predictors(checkpoint, ds, predictor_episodes)
        result["bip"] = result["predictors"].get("bip", result["bip"])
    console.print(
        _summary_table({"opponent model": summary}, f"held-out kitchens ({ds.n_windows:,} windows)")
    )
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(result, indent=2) + "\n")
    console.print(f"wrote {out / 'summary.json'}", highlight=False)
    if plot:
        try:
            png = save_confusion_png(
                conf, out / "confusion.png",
                f"goal kind, held-out kitchens 20-29: accuracy {summary['goal_kind_accuracy']:.3f}",
            )  # fmt: skip
            console.print(f"wrote {png}", highlight=False)
        except ImportError:
            err.print(
                "matplotlib is not installed: no confusion.png (the matrix is in summary.json)"
            )


def _eval_predictors(checkpoint: Path | None, ds, episodes: int) -> dict:
    """`om` (this checkpoint through `models.predictor`) and `bip` (`agents.planners`, where it
    exists) replayed through the GoalPredictor protocol on the same episodes."""
    import importlib.util

    from models.predictor import OpponentGoalPredictor
    from models.train_opponent import evaluate_predictor

    makers = {"om": lambda: OpponentGoalPredictor(checkpoint)}
    results: dict = {}
    try:
        found = importlib.util.find_spec("agents.planners.predictors") is not None
    except ModuleNotFoundError:
        found = False
    if found:
        from agents.planners.predictors import make_predictor

        makers["bip"] = lambda: make_predictor("bip")
    else:
        results["bip"] = {"available": False, "reason": "agents.planners offers no bip predictor"}
    for name, make in makers.items():
        with Progress(
            TextColumn(f"[bold]{name} predictor"), BarColumn(), MofNCompleteColumn(),
            TimeElapsedColumn(), console=err,
        ) as p:  # fmt: skip
            task = p.add_task("episodes", total=episodes)
            try:
                results[name] = evaluate_predictor(
                    make(),
                    ds,
                    episodes,
                    progress=lambda d, t, task=task: p.update(task, completed=d, total=t),
                )
            except Exception as e:  # another helper's predictor must not break this evaluation
                results[name] = {"available": False, "reason": f"{type(e).__name__}: {e}"}
    return results
