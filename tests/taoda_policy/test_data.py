"""Dataset format: write → load round trip, resume, split determinism, clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from taoda_policy.data import DatasetWriter, DemoDataset, progress_labels, progress_rate
from taoda_policy.errors import DatasetError, PolicyError
from taoda_policy.synthetic import synthetic_episode


def _episode(seed: int, task: str = "bottle_grasping", length: int = 6):
    return synthetic_episode(np.random.default_rng(seed), task, length)


def test_round_trip(tmp_path):
    steps, instr, route = _episode(0)
    w = DatasetWriter(tmp_path / "d", target_dim=2)
    assert w.add_episode(steps, instr, route, "bottle_grasping") == 0
    ds = DemoDataset(tmp_path / "d")
    ep = ds.episode(0)
    for k in ("ego", "left_wrist", "right_wrist"):
        np.testing.assert_array_equal(ep.images[k], steps[k])  # PNG is lossless
    for k in ("left_state", "right_state", "left_action", "right_action"):
        np.testing.assert_array_equal(getattr(ep, k), steps[k])
    np.testing.assert_array_equal(ep.targets, steps["targets"])
    np.testing.assert_allclose(ep.progress, np.linspace(0, 1, 6), atol=1e-6)
    assert ep.meta.instruction == instr and ep.meta.route == route and ep.meta.task == "bottle_grasping"
    info = json.loads((tmp_path / "d/meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["splits"] == {"train": "0:1"}
    assert info["total_frames"] == 6 and (tmp_path / "d/data/chunk-000/file-000.parquet").is_file()
    assert not list((tmp_path / "d").rglob("*.tmp"))
    # LeRobot's stats: over every frame, the two arms side by side in one state vector
    stats = json.loads((tmp_path / "d/meta/stats.json").read_text())
    both = np.concatenate([steps["left_state"], steps["right_state"]], axis=1)
    np.testing.assert_allclose(stats["observation.state"]["mean"], both.mean(0), rtol=1e-5)
    assert stats["observation.state"]["count"] == [6] and np.array(stats["observation.images.ego"]["mean"]).shape == (3, 1, 1)


def test_stats_over_episodes_are_those_of_all_frames(tmp_path):
    w = DatasetWriter(tmp_path / "d", target_dim=2)
    eps = [_episode(i, length=4 + 3 * i) for i in range(3)]
    for steps, instr, route in eps:
        w.add_episode(steps, instr, route, "bottle_grasping")
    stats = json.loads((tmp_path / "d/meta/stats.json").read_text())
    every = np.concatenate([np.concatenate([s["left_action"], s["right_action"]], axis=1) for s, _, _ in eps])
    for k, v in (("mean", every.mean(0)), ("std", every.std(0)), ("min", every.min(0)), ("max", every.max(0))):
        np.testing.assert_allclose(stats["action"][k], v, rtol=1e-5, atol=1e-6)
    assert stats["action"]["count"] == [len(every)] and stats["frame_index"]["max"] == [9.0]


def test_resume_continues_indices(tmp_path):
    w = DatasetWriter(tmp_path / "d", target_dim=2)
    for i in range(2):
        w.add_episode(*_episode(i), "bottle_grasping")
    w2 = DatasetWriter(tmp_path / "d", target_dim=2)
    assert w2.num_episodes == 2 and w2.has_episode(1) and not w2.has_episode(2)
    assert w2.add_episode(*_episode(5, "fruit_grasping"), "fruit_grasping") == 2
    ds = DemoDataset(tmp_path / "d")
    assert len(ds) == 3 and ds.episodes[2].task == "fruit_grasping" and ds.num_frames == 18


def test_resume_with_other_schema_is_refused(tmp_path):
    DatasetWriter(tmp_path / "d", target_dim=2)
    with pytest.raises(DatasetError) as exc:
        DatasetWriter(tmp_path / "d", target_dim=3)
    assert str(exc.value) == (f"cannot resume {tmp_path / 'd'}: it has fps 20.0, target_dim 2 and tcp False, "
                              f"the writer was given fps 20.0, target_dim 3 and tcp False")


def test_split_is_deterministic_trajectory_level(tiny_dataset):
    ds = DemoDataset(tiny_dataset)
    a, b = ds.split(seed=3), ds.split(seed=3)
    assert a == b
    train, held = a
    assert len(held) == 1 and sorted(train + held) == list(range(len(ds))) and not set(train) & set(held)
    assert ds.split(seed=4) != a or len(ds) < 3


def test_progress_labels():
    np.testing.assert_allclose(progress_labels(5), [0, 0.25, 0.5, 0.75, 1.0])
    with pytest.raises(DatasetError):
        progress_labels(1)


def test_progress_rate_is_the_steepest_label_slope():
    # the labels of the shortest episode rise fastest: 1 / (T_min - 1) per step
    assert progress_rate([5, 9, 3]) == pytest.approx(np.diff(progress_labels(3)).max()) == 0.5
    with pytest.raises(DatasetError, match="no episodes"):
        progress_rate([])
    with pytest.raises(DatasetError, match="at least 2 steps"):
        progress_rate([1, 10])


def test_corrupt_and_mismatched_files(tmp_path):
    w = DatasetWriter(tmp_path / "d", target_dim=2)
    w.add_episode(*_episode(0), "bottle_grasping")
    path = tmp_path / "d/data/chunk-000/file-000.parquet"
    path.write_bytes(b"not parquet")
    ds = DemoDataset(tmp_path / "d")
    with pytest.raises(DatasetError, match=r"^episode 0: corrupt parquet file "):
        ds.episode(0)
    path.unlink()
    with pytest.raises(DatasetError) as exc:
        ds.episode(0)
    assert str(exc.value) == f"episode 0: data file is missing: {path}"
    (tmp_path / "d/meta/info.json").write_text("{")
    with pytest.raises(PolicyError, match=r"info.json is not valid JSON"):
        DemoDataset(tmp_path / "d")
    with pytest.raises(DatasetError) as exc:
        DemoDataset(tmp_path / "nowhere")
    assert str(exc.value) == f"not a TAO-DA dataset: {tmp_path / 'nowhere/meta/info.json'} is missing"


def test_bad_episode_inputs(tmp_path):
    w = DatasetWriter(tmp_path / "d", target_dim=2)
    steps, instr, route = _episode(0)
    with pytest.raises(DatasetError, match="route must be one of"):
        w.add_episode(steps, instr, (0, 0), "bottle_grasping")
    with pytest.raises(DatasetError, match="unknown task 'nope'"):
        w.add_episode(steps, instr, route, "nope")
    bad = dict(steps, left_state=steps["left_state"][:, :7])
    with pytest.raises(DatasetError) as exc:
        w.add_episode(bad, instr, route, "bottle_grasping")
    assert str(exc.value) == "left_state must have shape (6, 8); got (6, 7)"
    assert w.num_episodes == 0


def _tcp_steps(seed: int, length: int = 6):
    steps, instr, route = _episode(seed, length=length)
    rng = np.random.default_rng(seed)
    for side in ("left", "right"):
        steps[f"{side}_tcp_state"] = rng.normal(size=(length, 9)).astype(np.float32)
        steps[f"{side}_tcp_action"] = rng.normal(size=(length, 10)).astype(np.float32)
    return steps, instr, route


def test_a_prefix_of_a_longer_timeline_keeps_its_progress_labels(tmp_path):
    """A relabelled policy rollout is the first 6 steps of an expert timeline of 21: its labels are t / 20,
    they survive the round trip (also read through shards), and the timeline's length is what caps the
    published progress's rise, not the prefix's."""
    from taoda_policy.data import open_dataset

    steps, instr, route = _episode(0)
    steps = dict(steps, progress=np.arange(6, dtype=np.float32) / 20)
    w = DatasetWriter(tmp_path / "d", target_dim=2)
    w.add_episode(steps, instr, route, "bottle_grasping")
    w.add_episode(*_episode(1), "bottle_grasping")  # a plain one beside it
    for ds in (DemoDataset(tmp_path / "d"), open_dataset(f"{tmp_path / 'd'},{tmp_path / 'd'}")):
        np.testing.assert_allclose(ds.episode(0).progress, np.arange(6) / 20, atol=1e-7)
        assert ds.episodes[0].progress_end == pytest.approx(0.25) and ds.episodes[0].timeline_length == 21
        assert ds.episodes[1].progress_end == 1.0 and ds.episodes[1].timeline_length == 6
        np.testing.assert_allclose(ds.episode(1).progress, np.linspace(0, 1, 6), atol=1e-6)
    for bad in (np.arange(6) / 4.0, -np.arange(6)[::-1] / 20, np.zeros(6), np.arange(5) / 20):
        with pytest.raises(DatasetError, match="progress must"):
            w.add_episode(dict(steps, progress=bad), instr, route, "bottle_grasping")
    # The rest of a timeline from its step 15 (a takeover): it keeps its offset, and the timeline its length.
    w.add_episode(dict(steps, progress=np.arange(15, 21, dtype=np.float32) / 20), instr, route, "bottle_grasping",
                  frame_offset=15)
    m = DemoDataset(tmp_path / "d").episodes[2]
    assert m.frame_offset == 15 and m.progress_end == 1.0 and m.timeline_length == 21
    assert DemoDataset(tmp_path / "d").episodes[0].frame_offset == 0
    with pytest.raises(DatasetError, match="frame_offset must be"):
        w.add_episode(steps, instr, route, "bottle_grasping", frame_offset=-1)


def test_task_space_columns_round_trip_and_shards_read_as_one(tmp_path):
    from taoda_policy.data import open_dataset

    for shard, seeds in (("a", (0, 1)), ("b", (2,))):
        w = DatasetWriter(tmp_path / shard, target_dim=2, tcp=True)
        for s in seeds:
            w.add_episode(*_tcp_steps(s), "bottle_grasping")
    ds = open_dataset(f"{tmp_path / 'a'},{tmp_path / 'b'}")
    assert len(ds) == 3 and [m.episode_index for m in ds.episodes] == [0, 1, 2]
    steps, _, _ = _tcp_steps(2)
    ep = ds.episode(2)  # the first episode of the second shard
    assert ep.meta.episode_index == 2
    np.testing.assert_array_equal(ep.tcp_state["right"], steps["right_tcp_state"])
    np.testing.assert_array_equal(ep.tcp_action["left"], steps["left_tcp_action"])
    # Views of chosen steps only (what pretraining and the cache decode).
    part = ds.episode(2, image_frames=np.array([1, 4]))
    np.testing.assert_array_equal(part.images["ego"], steps["ego"][[1, 4]])
    with pytest.raises(DatasetError, match="differ in fps, target_dim or tcp columns"):
        DatasetWriter(tmp_path / "c", target_dim=2).add_episode(*_episode(5), "bottle_grasping")
        open_dataset([tmp_path / "a", tmp_path / "c"])
    with pytest.raises(DatasetError, match="missing per-step arrays"):
        DatasetWriter(tmp_path / "a", target_dim=2, tcp=True).add_episode(*_episode(6), "bottle_grasping")


def test_one_cache_serves_joint_and_task_space_heads(tmp_path):
    import dataclasses

    from taoda_policy.config import load
    from taoda_policy.features import build_feature_cache, restate_cache
    from taoda_policy.model import TaoDaModel

    w = DatasetWriter(tmp_path / "d", target_dim=2, tcp=True)
    for s in (0, 1):
        w.add_episode(*_tcp_steps(s, length=9), "bottle_grasping")
    ds = DemoDataset(tmp_path / "d")
    tcp_cfg = load("tiny_tcp_test").model
    cache = build_feature_cache(TaoDaModel(tcp_cfg), ds, [0, 1], frame_stride=2)
    assert cache["state"].shape == (10, 2, 17) and cache["chunk"].shape == (10, 2, 16, 10)
    joint = restate_cache(TaoDaModel(dataclasses.replace(tcp_cfg, action_space="joint")), ds, cache)
    ep = ds.episode(1)
    rows = (cache["episode"] == 1).numpy()
    np.testing.assert_array_equal(joint["state"][rows][:, 0].numpy(), ep.left_state[::2])
    np.testing.assert_array_equal(joint["chunk"][rows][:, 1, 0].numpy(), ep.right_action[::2])
    assert joint["e_full"] is cache["e_full"]  # the features are shared, not re-encoded


def test_a_task_can_be_left_out_of_a_dataset(tmp_path):
    """``DIR!TASK`` (and ``DIR:N!TASK``) leaves a task's episodes out: the rest are numbered 0.. and each
    is still read from its own file; an unknown task or an empty remainder is a clear error."""
    from taoda_policy.data import open_dataset

    w = DatasetWriter(tmp_path / "a", target_dim=2)
    tasks = ["bottle_grasping", "steamer_delivery_left", "fruit_grasping", "steamer_delivery_left"]
    for i, t in enumerate(tasks):
        w.add_episode(*_episode(i, t), t)
    ds = open_dataset(f"{tmp_path / 'a'}!steamer_delivery_left")
    assert [m.task for m in ds.episodes] == ["bottle_grasping", "fruit_grasping"]
    assert [m.episode_index for m in ds.episodes] == [0, 1]
    assert ds.episode_path(1).name == "file-002.parquet"
    np.testing.assert_array_equal(ds.episode(1).left_state, _episode(2, "fruit_grasping")[0]["left_state"])
    two = open_dataset(f"{tmp_path / 'a'}:2!steamer_delivery_left,{tmp_path / 'a'}!bottle_grasping!fruit_grasping")
    assert [m.task for m in two.episodes] == ["bottle_grasping", "steamer_delivery_left", "steamer_delivery_left"]
    assert two.episode_path(2).name == "file-003.parquet"
    with pytest.raises(DatasetError, match="cannot leave out unknown task"):
        open_dataset(f"{tmp_path / 'a'}!steamer_delivery_lef")
    with pytest.raises(DatasetError, match="leaves no episode"):
        open_dataset(f"{tmp_path / 'a'}:1!bottle_grasping")


def test_a_file_holding_several_episodes_as_lerobot_packs_them_reads_per_episode(tmp_path):
    """LeRobot packs episodes into one data file up to 100 MB; our loader finds each one's rows there."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    w = DatasetWriter(tmp_path / "d", target_dim=2)
    eps = [_episode(i, length=5 + i) for i in range(3)]
    for steps, instr, route in eps:
        w.add_episode(steps, instr, route, "bottle_grasping")
    data = tmp_path / "d/data/chunk-000"
    packed = pa.concat_tables([pq.read_table(data / f"file-{i:03d}.parquet") for i in range(3)])
    pq.write_table(packed, data / "file-000.parquet")
    for i in (1, 2):
        (data / f"file-{i:03d}.parquet").unlink()
    meta = tmp_path / "d/meta/episodes/chunk-000/file-000.parquet"
    table = pq.read_table(meta)
    table = table.set_column(table.column_names.index("data/file_index"), "data/file_index", pa.array([0, 0, 0]))
    pq.write_table(table, meta)
    ds = DemoDataset(tmp_path / "d")
    for i, (steps, _, _) in enumerate(eps):
        ep = ds.episode(i)
        np.testing.assert_array_equal(ep.right_action, steps["right_action"])
        np.testing.assert_array_equal(ep.images["ego"], steps["ego"])
    assert len({ds.episode_key(i) for i in range(3)}) == 3  # one file, three episodes: three cache keys
