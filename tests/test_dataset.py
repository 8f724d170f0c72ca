"""The opponent-model dataset: layout, determinism, labels against a kernel replay, Unknown, the
train/val split, the file format and the statistics (models/dataset.py)."""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest

from benchmark import catalogue as cat
from benchmark import config
from benchmark.kitchens import TEST_KITCHENS, TRAIN_KITCHENS, load_kitchen
from benchmark.world import types as T
from benchmark.world.env import SmartHelpEnv
from benchmark.world.episodes import sample_training_episode
from models import dataset as D

N_SMALL = 2000
N = cat.N_SLOTS


@pytest.fixture(scope="module")
def ds() -> D.Dataset:
    return D.build_dataset(N_SMALL, seed=0)


@pytest.fixture(scope="module")
def val() -> D.Dataset:
    return D.build_dataset(500, kitchens=TEST_KITCHENS, seed=1)


def test_shapes_and_dtypes(ds: D.Dataset) -> None:
    assert len(ds) == ds.n_windows == N_SMALL
    assert ds.header["n_windows"] == N_SMALL and ds.header["window"] == 5
    for name, (dtype, shape) in D.FIELDS.items():
        lead = ds.n_episodes if name.startswith("episode_") else N_SMALL
        a = getattr(ds, name)
        assert a.dtype == np.dtype(dtype), name
        assert a.shape == (lead, *shape), name
    rows = np.arange(0, N_SMALL, 97)
    b = ds.batch(rows)
    B = rows.size
    assert b["frame_valid"].shape == (B, 5) and b["frame_valid"].dtype == bool
    assert b["entity_type"].shape == (B, 5, N) and b["entity_type"].dtype == np.uint8
    assert b["position"].shape == (B, 5, N, 3) and b["position"].dtype == np.float32
    assert b["agent_position"].shape == (B, 5, 2, 3)
    assert b["goal_kind"].shape == (B,) and b["capability"].shape == (B, 6)
    # Padding frames are zero (slot references -1); the last frame is always real.
    pad = ~b["frame_valid"]
    assert b["frame_valid"][:, -1].all()
    assert not b["present"][pad].any() and not b["agent_visible"][pad].any()
    assert (b["parent_slot"][pad] == -1).all() and (b["position"][pad] == 0).all()
    # Static facts of the observation.
    assert ds.agent_visible[:, D.HELPER].all()
    assert (ds.height == ds.position[..., 2]).all()
    assert set(np.unique(ds.kitchen)) <= set(TRAIN_KITCHENS)


def test_windows_are_consecutive_frames_of_one_episode(ds: D.Dataset) -> None:
    rows = ds.window_rows()
    for i in range(0, N_SMALL, 13):
        expect = [
            j if j >= 0 and ds.episode[j] == ds.episode[i] else -1 for j in range(i - 4, i + 1)
        ]
        assert rows[i].tolist() == expect
    valid = rows >= 0
    assert (valid == (ds.step[:, None] >= np.arange(4, -1, -1)[None, :])).all()
    # Episodes are contiguous blocks starting at step 0, in episode order.
    starts = np.flatnonzero(np.diff(ds.episode.astype(np.int64), prepend=-1) != 0)
    assert (ds.step[starts] == 0).all() and (np.diff(ds.episode[starts]) > 0).all()
    # Every episode's rows are its steps before it ended (the last one may be cut).
    for e in np.unique(ds.episode)[:-1]:
        assert (ds.episode == e).sum() == ds.episode_length[e]


def test_unknown_exactly_when_main_unseen_in_all_frames(ds: D.Dataset) -> None:
    ep, seen = ds.episode, ds.agent_visible[:, D.MAIN]
    for i in range(N_SMALL):
        frames = [j for j in range(max(0, i - 4), i + 1) if ep[j] == ep[i]]
        unknown = not seen[frames].any()
        assert (ds.goal_kind[i] == T.G_UNKNOWN) == unknown
        if not unknown:
            assert ds.goal_kind[i] == ds.goal_kind_true[i]
    assert (ds.goal_kind_true != T.G_UNKNOWN).all()
    assert 0 < ds.statistics()["unknown_fraction"] < 1


def test_labels_agree_with_kernel_replay(ds: D.Dataset) -> None:
    """Replay whole episodes with the stored helper actions and check every frame and label."""
    env = SmartHelpEnv(list(TRAIN_KITCHENS))
    starts = np.flatnonzero(np.diff(ds.episode.astype(np.int64), prepend=-1) != 0)
    picks = sorted(set(np.linspace(0, starts.size - 2, 5).astype(int).tolist()))
    for e_row in starts[picks]:
        e = int(ds.episode[e_row])
        kid, seed = int(ds.episode_kitchen[e]), int(ds.episode_seed[e])
        assert seed == D.episode_seed(0, e) and kid == sorted(TRAIN_KITCHENS)[e % 20]
        episode = sample_training_episode(load_kitchen(kid), seed)
        assert episode.task_id == ds.episode_task[e]
        assert episode.capability_type_id == ds.episode_capability_type[e]
        np.testing.assert_array_equal(episode.capability, ds.episode_capability[e])
        state = env.reset(jax.random.key(0), episode)
        rows = np.flatnonzero(ds.episode == e)
        for t, i in enumerate(rows):
            assert ds.step[i] == t
            assert not bool(state.terminated | state.truncated)
            obs, w = state.obs, state.world
            assert bool(obs.main.visible) == ds.agent_visible[i, D.MAIN]
            np.testing.assert_array_equal(np.asarray(obs.visible), ds.visible[i])
            np.testing.assert_array_equal(np.asarray(obs.parent_slot), ds.parent_slot[i])
            np.testing.assert_array_equal(np.asarray(obs.is_open), ds.is_open[i])
            np.testing.assert_array_equal(int(obs.main.last_verb), ds.agent_last_verb[i, D.MAIN])
            np.testing.assert_allclose(np.asarray(obs.position), ds.position[i], atol=1e-2)
            np.testing.assert_allclose(float(obs.helper.yaw), ds.agent_yaw[i, D.HELPER], atol=1e-2)
            # Labels straight from the kernel state and the sampled episode's goals.
            p = int(w.pointer)
            assert p == ds.pointer[i]
            if p < episode.n_goals:
                kind, obj, rec = (int(x) for x in episode.goals[p])
            else:
                kind, obj, rec = T.G_WAIT, -1, -1
            assert ds.goal_kind_true[i] == kind
            assert ds.goal_object_slot[i] == obj and ds.goal_receptacle_slot[i] == rec
            types = load_kitchen(kid).entity_type
            assert ds.goal_object_type[i] == (types[obj] if obj >= 0 else 0)
            assert ds.goal_receptacle_type[i] == (types[rec] if rec >= 0 else 0)
            state = env.step(state, int(ds.helper_action[i]))
        if rows.size == ds.episode_length[e]:  # not cut: it must end right here
            assert bool(state.terminated | state.truncated)
            assert bool(state.terminated) == ds.episode_terminated[e]


def test_helper_actions_are_in_its_mask(ds: D.Dataset) -> None:
    assert (ds.helper_action >= 0).all() and (ds.helper_action < T.N_ACTIONS).all()
    assert len(np.unique(ds.helper_action)) > 20  # random, not a constant policy


def assert_prefix(small: D.Dataset, big: D.Dataset) -> None:
    n, e = small.n_windows, small.n_episodes
    for name in D.ROW_FIELDS:
        np.testing.assert_array_equal(getattr(small, name), getattr(big, name)[:n], name)
    for name in D.EPISODE_FIELDS:
        np.testing.assert_array_equal(getattr(small, name), getattr(big, name)[:e], name)


def test_determinism_and_prefix(ds: D.Dataset) -> None:
    again = D.build_dataset(N_SMALL, seed=0)
    for name in D.FIELDS:
        np.testing.assert_array_equal(getattr(again, name), getattr(ds, name), err_msg=name)
    # A smaller dataset is a prefix of the larger one (same compiled batch shape).
    small = D.build_dataset(700, seed=0, batch_size=128)
    assert_prefix(small, ds)
    other = D.build_dataset(700, seed=5, batch_size=128)
    assert not np.array_equal(other.episode_seed[:10], small.episode_seed[:10])
    assert not np.array_equal(other.goal_kind, small.goal_kind)


@pytest.mark.slow  # one more compile (another batch shape)
def test_batch_size_changes_nothing(ds: D.Dataset) -> None:
    assert_prefix(D.build_dataset(700, seed=0, batch_size=64), ds)


def test_train_val_separation(ds: D.Dataset, val: D.Dataset) -> None:
    assert ds.header["split"] == "train" and val.header["split"] == "val"
    assert set(np.unique(val.kitchen)) <= set(TEST_KITCHENS)
    assert set(np.unique(val.kitchen)) == set(TEST_KITCHENS)  # round robin covers all ten
    D.assert_disjoint(ds, val)
    with pytest.raises(AssertionError, match="share kitchens"):
        D.assert_disjoint(ds, ds)
    with pytest.raises(ValueError, match="mix training kitchens"):
        D.build_dataset(10, kitchens=[0, 1, 25])
    assert D.split_of([20, 29]) == "val" and D.split_of([3]) == "train"


def test_bad_arguments() -> None:
    for kw in ({"n_windows": 0}, {"window": 0}, {"seed": -1}, {"kitchens": []}):
        with pytest.raises(ValueError):
            D.build_dataset(**{"n_windows": 10, **kw})


def test_save_load_round_trip_and_schema_errors(ds: D.Dataset, tmp_path) -> None:
    path = ds.save(tmp_path / "train.npz")
    assert path == tmp_path / "train.npz" and path.stat().st_size < 100 * N_SMALL
    back = D.Dataset.load(path)
    assert back.header == ds.header
    for name in D.FIELDS:
        a, b = getattr(back, name), getattr(ds, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    with np.load(path) as z:
        header = json.loads(bytes(z["header"]).decode())
        arrays = {k: z[k] for k in z.files if k != "header"}
    assert header["schema_version"] == D.SCHEMA_VERSION
    assert header["statistics"]["n_windows"] == N_SMALL
    header["schema_version"] = D.SCHEMA_VERSION + 1
    blob = np.frombuffer(json.dumps(header).encode(), np.uint8)
    np.savez(tmp_path / "future.npz", header=blob, **arrays)
    with pytest.raises(D.DatasetSchemaError, match="schema version"):
        D.Dataset.load(tmp_path / "future.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(D.DatasetSchemaError, match="not a"):
        D.Dataset.load(tmp_path / "other.npz")


def test_statistics_sum_to_window_count(ds: D.Dataset) -> None:
    s = ds.statistics()
    n = ds.n_windows
    for key in ("goal_kind", "goal_kind_true", "capability_type", "task", "kitchen"):
        assert sum(s[key].values()) == n, key
    for key in ("goal_kind_fraction", "capability_type_fraction", "task_fraction"):
        assert abs(sum(s[key].values()) - 1.0) < 1e-9
    assert sum(s["task_episodes"].values()) == s["n_episodes"] == ds.n_episodes
    assert sum(s["capability_type_episodes"].values()) == ds.n_episodes
    assert s["unknown_fraction"] == s["goal_kind"]["Unknown"] / n
    assert set(s["goal_kind"]) == set(T.GOAL_KINDS)
    assert set(s["capability_type"]) == set(config.CAPABILITY_TYPES)
    table = ds.statistics_table()
    assert "| Unknown |" in table and "| ArrangeRoom |" in table and f"{n:,}" in table
    assert all(line.startswith("|") for line in table.splitlines()[2:] if line)


def test_cli_build_and_stats(tmp_path, capsys) -> None:
    out = tmp_path / "d.npz"
    assert D.main(["build", "--out", str(out), "--n", str(N_SMALL)]) == 0
    assert "| goal kind |" in capsys.readouterr().out
    assert D.Dataset.load(out).n_windows == N_SMALL
    assert D.main(["build", "--out", str(out)]) == 2  # exists
    assert D.main(["stats", str(out)]) == 0
    assert "| KeepOpen |" in capsys.readouterr().out
