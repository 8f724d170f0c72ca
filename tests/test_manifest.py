"""The official episode manifest: valid, reproducible from the generator, with correct d_i."""

from __future__ import annotations

import json
from collections import Counter

import pytest

from benchmark import config
from benchmark import manifest as mf
from benchmark.world.env import SmartHelpEnv
from benchmark.world.protocol import main_alone_done, make_test_episode
from benchmark.world.search import min_steps


@pytest.fixture(scope="module")
def manifest():
    return mf.load_manifest()


def test_official_manifest_covers_the_protocol(manifest):
    entries = manifest["episodes"]
    assert manifest["schema_version"] == mf.SCHEMA_VERSION and len(manifest["hash"]) == 64
    assert [e["index"] for e in entries] == list(range(len(entries)))
    counts = Counter((e["task"], e["capability_type"]) for e in entries)
    assert set(counts) == set(config.TEST_PAIRS)
    assert set(counts.values()) == {10 * len(manifest["seeds"])}
    assert len(mf.select(manifest, 3)) == 420
    assert all(e["min_steps"] is not None and e["min_steps"] >= 1 for e in entries)


def test_entries_are_reproduced_by_the_generator(manifest):
    env = SmartHelpEnv([20, 27])
    sample = [e for e in manifest["episodes"] if e["kitchen"] in (20, 27)][::9]
    for e in sample:
        ep = make_test_episode(env, e["kitchen"], e["task"], e["capability_type"], e["seed"])
        assert ep.key() == mf.episode_of(e).key(), e["index"]
    # Every stored episode needs help: the main agent alone does not finish it.
    eps = [mf.episode_of(e) for e in manifest["episodes"] if e["kitchen"] in (20, 27)]
    assert not main_alone_done(env, eps).any()


def test_stored_min_steps_are_the_search_result(manifest):
    env = SmartHelpEnv([21])
    for e in [e for e in manifest["episodes"] if e["kitchen"] == 21][::23]:
        result = min_steps(env, mf.episode_of(e))
        assert (result.steps, result.exact) == (e["min_steps"], e["min_steps_exact"])


def test_bad_manifests_are_rejected(tmp_path, manifest):
    with pytest.raises(mf.ManifestError, match="does not exist"):
        mf.load_manifest(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(mf.ManifestError, match="not valid JSON"):
        mf.load_manifest(bad)
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"schema_version": 0}))
    with pytest.raises(mf.ManifestError, match="schema version 0"):
        mf.load_manifest(old)
    stale = tmp_path / "stale.json"
    data = {k: v for k, v in manifest.items() if k not in ("hash", "path")}
    data["kitchen_digests"] = {**data["kitchen_digests"], "20": "0" * 64}
    stale.write_text(json.dumps(data))
    with pytest.raises(mf.ManifestError, match="no longer matches"):
        mf.load_manifest(stale)
    with pytest.raises(mf.ManifestError, match="out of range"):
        mf.select(manifest, 6)
    with pytest.raises(mf.ManifestError, match=r"\[3\]"):
        mf.select(manifest, 1, kitchens=[3])
