"""Demonstration dataset: on-disk format, writer and loader.

The format is LeRobot's dataset format v3.0 (``codebase_version`` "v3.0"), so that LeRobot's own
``LeRobotDataset`` opens it (tested with LeRobot's reader in its own environment:
``tests/taoda_policy/test_lerobot_format.py``), and our training reads the same files::

    <root>/
      meta/info.json                         LeRobot's info: fps, features, totals, paths, splits
      meta/stats.json                        per feature: min, max, mean, std, count over every frame
                                             (images: per channel, in [0, 1], over every 4th frame)
      meta/tasks.parquet                     the task texts (the episodes' instructions), pandas-indexed
                                             by text, column task_index
      meta/episodes/chunk-000/file-000.parquet   one row per episode (see below)
      data/chunk-CCC/file-FFF.parquet        the frames, one file per episode (episode = CCC * 1000 + FFF)

LeRobot packs episodes into files up to 100 MB; a reader finds each episode's rows through its
``data/chunk_index``, ``data/file_index`` and ``dataset_from_index`` / ``dataset_to_index``, so one
episode per file is the same format, and lets an interrupted recording resume by appending files.

Per-frame features (T rows per episode, step t = 0..T-1):

| feature | dtype / shape | meaning |
|---|---|---|
| observation.images.ego / .left_wrist / .right_wrist | image (64, 64, 3) (PNG bytes, LeRobot's image struct) | the three views |
| observation.state | float32 (16,) | left arm: 7 joint angles [rad] + gripper opening [0, 1]; then the right arm |
| action | float32 (16,) | left arm: 7 absolute joint targets [rad] + gripper command [0, 1]; then the right arm |
| observation.state.tcp | float32 (18,), only if tcp | each arm's TCP pose in the torso frame: position [m] + first two rotation-matrix columns (left, right) |
| action.tcp | float32 (20,), only if tcp | each arm's TCP pose the joint targets put the hand at (9) + gripper command (left, right) |
| observation.targets | float32 (target_dim,), only if target_dim > 0 | simulator ground truth for encoder pretraining (``restaurant.demos.ground_truth``) |
| progress | float32 | t / (T - 1) in [0, 1], normalised trajectory time |
| timestamp | float32 | t / fps [s] |
| frame_index, episode_index, index, task_index | int64 | step in episode, episode, global frame, row of meta/tasks.parquet |

Per-episode rows of ``meta/episodes``: LeRobot's ``episode_index``, ``tasks`` (the instruction),
``length``, ``data/chunk_index``, ``data/file_index``, ``dataset_from_index``, ``dataset_to_index``,
``meta/episodes/chunk_index``, ``meta/episodes/file_index`` and ``stats/<feature>/<stat>``; and ours:
``taoda/task`` (the task's name in ``taoda_policy.constants.TASK_NAMES``) and ``taoda/route``
([r_L, r_R], the DAIR label).

Writes are atomic per file (``<name>.tmp``, fsync, rename): the episode's data file first, then
the episodes table, tasks, stats and info. The episodes table is the truth: a writer resuming a
dataset reads it, and a crash between renames leaves a readable dataset (an orphan data file is
overwritten by the next episode of the same index).
"""

from __future__ import annotations

import io
import json
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Mapping

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from PIL import Image

from taoda_policy.constants import CONTROL_HZ, IMAGE_SIZE, ROUTE_CLASSES, STATE_DIM, TASK_NAMES, VIEW_KEYS
from taoda_policy.errors import DatasetError

CODEBASE_VERSION = "v3.0"  # LeRobot's dataset format
CHUNKS_SIZE = 1000  # files per chunk directory (LeRobot's default)
DATA_FILE_SIZE_MB = 100  # LeRobot's limit per data file; ours hold one episode each, far below it
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
TASKS_PATH = "meta/tasks.parquet"
IMAGE_STATS_EVERY = 4  # image stats sample every this many frames of an episode

IMAGE_COLUMNS = {k: f"observation.images.{k}" for k in VIEW_KEYS}
STATE_COLUMN, ACTION_COLUMN = "observation.state", "action"
TCP_STATE_COLUMN, TCP_ACTION_COLUMN = "observation.state.tcp", "action.tcp"
TARGET_COLUMN = "observation.targets"
TCP_STATE_DIM = 9  # TCP position [m] + 6-D rotation, torso frame
TCP_ACTION_DIM = 10  # commanded TCP pose (9) + gripper command
INDEX_COLUMNS = ("frame_index", "episode_index", "index", "task_index")
_JOINT_NAMES = [f"{side}_{j}" for side in ("left", "right") for j in [*(f"joint_{i}" for i in range(7)), "gripper"]]
_TCP_STATE_NAMES = [f"{side}_{n}" for side in ("left", "right")
                    for n in ("x", "y", "z", "r00", "r10", "r20", "r01", "r11", "r21")]
_TCP_ACTION_NAMES = [f"{side}_{n}" for side in ("left", "right")
                     for n in ("x", "y", "z", "r00", "r10", "r20", "r01", "r11", "r21", "gripper")]


def feature_schema(target_dim: int, tcp: bool = False) -> dict[str, dict]:
    """The `features` entry of meta/info.json for a dataset with `target_dim` targets (and TCP columns)."""
    feats: dict[str, dict] = {}
    for col in IMAGE_COLUMNS.values():
        feats[col] = {"dtype": "image", "shape": [IMAGE_SIZE, IMAGE_SIZE, 3], "names": ["height", "width", "channels"]}
    feats[STATE_COLUMN] = {"dtype": "float32", "shape": [2 * STATE_DIM], "names": _JOINT_NAMES}
    feats[ACTION_COLUMN] = {"dtype": "float32", "shape": [2 * STATE_DIM], "names": _JOINT_NAMES}
    if tcp:
        feats[TCP_STATE_COLUMN] = {"dtype": "float32", "shape": [2 * TCP_STATE_DIM], "names": _TCP_STATE_NAMES}
        feats[TCP_ACTION_COLUMN] = {"dtype": "float32", "shape": [2 * TCP_ACTION_DIM], "names": _TCP_ACTION_NAMES}
    if target_dim > 0:
        feats[TARGET_COLUMN] = {"dtype": "float32", "shape": [target_dim], "names": None}
    feats["progress"] = {"dtype": "float32", "shape": [1], "names": None}
    feats["timestamp"] = {"dtype": "float32", "shape": [1], "names": None}
    for col in INDEX_COLUMNS:
        feats[col] = {"dtype": "int64", "shape": [1], "names": None}
    return feats


def _schema_of(features: dict[str, dict]) -> tuple[int, bool]:
    """(target_dim, tcp) of a TAO-DA feature schema, or a DatasetError naming what differs."""
    target_dim = int(features[TARGET_COLUMN]["shape"][0]) if TARGET_COLUMN in features else 0
    tcp = TCP_STATE_COLUMN in features
    if features != feature_schema(target_dim, tcp):
        want, have = set(feature_schema(target_dim, tcp)), set(features)
        raise DatasetError(f"feature schema is not a TAO-DA dataset's: missing {sorted(want - have)}, "
                           f"unexpected {sorted(have - want)}, or a feature's dtype, shape or names differ")
    return target_dim, tcp


def _hf_features(features: dict[str, dict]) -> bytes:
    """The Hugging Face ``datasets`` schema a data file carries (its parquet metadata), as LeRobot writes it."""
    out = {}
    for name, f in features.items():
        if f["dtype"] == "image":
            out[name] = {"_type": "Image"}
        elif f["shape"] == [1]:
            out[name] = {"dtype": f["dtype"], "_type": "Value"}
        else:
            out[name] = {"feature": {"dtype": f["dtype"], "_type": "Value"}, "length": f["shape"][0], "_type": "List"}
    return json.dumps({"info": {"features": out}}).encode()


def progress_labels(length: int) -> np.ndarray:
    """Progress labels t / (T − 1) for t = 0..T−1: (T,) float32 in [0, 1]."""
    if length < 2:
        raise DatasetError(f"an episode needs at least 2 steps; got {length}")
    return (np.arange(length, dtype=np.float32) / np.float32(length - 1)).astype(np.float32)


def progress_rate(lengths: list[int]) -> float:
    """The fastest rise of :func:`progress_labels` over episodes of these lengths, per step:
    1 / (T_min − 1). The policy's published progress rises no faster (``TaoDaPolicy``)."""
    if not lengths:
        raise DatasetError("no episodes to take a progress rate from")
    shortest = min(lengths)
    if shortest < 2:
        raise DatasetError(f"an episode needs at least 2 steps; got {shortest}")
    return 1.0 / (shortest - 1)


@dataclass(frozen=True)
class EpisodeMeta:
    """One episode's row of meta/episodes (the fields training uses)."""

    episode_index: int
    length: int  # T [steps]
    instruction: str
    route: tuple[int, int]  # (r_L, r_R)
    task: str  # a name in TASK_NAMES
    task_index: int  # its index in TASK_NAMES (not LeRobot's task_index, which numbers the instructions)
    progress_end: float = 1.0  # the progress label of its last step: < 1 for a relabelled prefix of a longer
    #   timeline (``add_episode`` with explicit ``progress``)
    frame_offset: int = 0  # the timeline's step its first step is: > 0 for a part that starts later (a takeover)

    @property
    def timeline_length(self) -> int:
        """Steps of the whole timeline its progress labels count (T for a plain episode): what the published
        progress's rise is capped by (``progress_rate``)."""
        if self.progress_end >= 1.0 and self.frame_offset == 0:
            return self.length
        return int(round(1 + (self.frame_offset + self.length - 1) / self.progress_end))


@dataclass(frozen=True)
class Episode:
    """A loaded episode: per-step arrays (T = length) plus its meta.

    images: view name → (T, 64, 64, 3) uint8; left_state, right_state, left_action,
    right_action: (T, 8) float32; progress: (T,) float32; targets: (T, K) float32 or None;
    tcp_state: side → (T, 9), tcp_action: side → (T, 10) float32, or None (dataset without TCP columns).
    """

    meta: EpisodeMeta
    images: dict[str, np.ndarray]
    left_state: np.ndarray
    right_state: np.ndarray
    left_action: np.ndarray
    right_action: np.ndarray
    progress: np.ndarray
    targets: np.ndarray | None
    tcp_state: dict[str, np.ndarray] | None = None
    tcp_action: dict[str, np.ndarray] | None = None


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _parquet_bytes(table: pa.Table) -> bytes:
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf)
    return buf.getvalue().to_pybytes()


def _encode_png(img: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(img, mode="RGB").save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def _encode_frames(frames: np.ndarray) -> list[bytes]:
    """PNG bytes of each frame; a frame equal to the one before (a view repeated between renders) reuses its bytes."""
    out: list[bytes] = []
    for i, im in enumerate(frames):
        out.append(out[-1] if i and np.array_equal(im, frames[i - 1]) else _encode_png(im))
    return out


def _read_info(root: Path) -> dict:
    path = root / "meta" / "info.json"
    try:
        info = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"not a TAO-DA dataset: {path} is missing") from None
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path} is not valid JSON: {exc.msg}") from None
    if not isinstance(info, dict) or info.get("codebase_version") != CODEBASE_VERSION:
        got = info.get("codebase_version") if isinstance(info, dict) else None
        raise DatasetError(f"{path}: unsupported dataset format {got!r}; expected LeRobot's {CODEBASE_VERSION!r}")
    for key in ("fps", "features", "total_episodes", "data_path"):
        if key not in info:
            raise DatasetError(f"{path} is missing key {key!r}")
    if info["data_path"] != DATA_PATH:
        raise DatasetError(f"{path}: data_path {info['data_path']!r} is not {DATA_PATH!r}")
    try:
        info["target_dim"], info["tcp"] = _schema_of(info["features"])
    except (KeyError, TypeError, IndexError):
        raise DatasetError(f"{path}: malformed features entry") from None
    except DatasetError as exc:
        raise DatasetError(f"{path}: {exc}") from None
    return info


def _read_episodes(root: Path) -> list[dict]:
    """The rows of meta/episodes (no stats columns), checked to be this format's."""
    path = root / EPISODES_PATH
    if not path.exists():
        return []
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise DatasetError(f"corrupt parquet file {path} ({exc})") from None
    need = ["episode_index", "length", "tasks", "taoda/task", "taoda/route", "dataset_from_index",
            "data/chunk_index", "data/file_index"]
    missing = [c for c in need if c not in table.column_names]
    if missing:
        raise DatasetError(f"{path}: not a TAO-DA episodes table (missing columns {missing})")
    rows = table.select([c for c in table.column_names if not c.startswith("stats/")]).to_pylist()
    for i, r in enumerate(rows):
        if r["episode_index"] != i:
            raise DatasetError(f"{path}: episode {i} is listed with index {r['episode_index']}")
    return rows


def _episode_meta(d: dict, where: str) -> EpisodeMeta:
    try:
        task = str(d["taoda/task"])
        meta = EpisodeMeta(int(d["episode_index"]), int(d["length"]), str(d["tasks"][0]),
                           (int(d["taoda/route"][0]), int(d["taoda/route"][1])), task, TASK_NAMES.index(task),
                           1.0 if d.get("taoda/progress_end") is None else float(d["taoda/progress_end"]),
                           0 if d.get("taoda/frame_offset") is None else int(d["taoda/frame_offset"]))
    except ValueError:
        raise DatasetError(f"{where}: episode {d.get('episode_index')} has unknown task {d.get('taoda/task')!r}") from None
    except (KeyError, IndexError, TypeError) as exc:
        raise DatasetError(f"{where}: malformed episode entry ({type(exc).__name__}: {exc})") from None
    if meta.route not in ROUTE_CLASSES:
        raise DatasetError(f"{where}: episode {meta.episode_index} has invalid route {list(meta.route)}")
    return meta


def _stats(a: np.ndarray) -> dict[str, list]:
    """min, max, mean, std, count over the first axis (LeRobot's per-episode stats)."""
    a = np.asarray(a, dtype=np.float64)
    return {"min": a.min(0).tolist(), "max": a.max(0).tolist(), "mean": a.mean(0).tolist(),
            "std": a.std(0).tolist(), "count": [int(a.shape[0])]}


def _image_stats(frames: np.ndarray) -> dict[str, list]:
    """Per channel over (frames, height, width), pixels in [0, 1]: shape (3, 1, 1) as LeRobot keeps them."""
    x = np.asarray(frames[::IMAGE_STATS_EVERY], dtype=np.float64).transpose(3, 0, 1, 2).reshape(3, -1) / 255.0

    def c(v: np.ndarray) -> list:
        return v.reshape(3, 1, 1).tolist()

    return {"min": c(x.min(1)), "max": c(x.max(1)), "mean": c(x.mean(1)), "std": c(x.std(1)),
            "count": [int(x.shape[1] // (frames.shape[1] * frames.shape[2]))]}


def _aggregate(parts: list[dict[str, list]]) -> dict[str, list]:
    """Stats over episodes from their own: count-weighted mean, the pooled variance, extreme min / max."""
    n = np.array([p["count"][0] for p in parts], np.float64)
    mean = np.array([p["mean"] for p in parts], np.float64)
    var = np.array([p["std"] for p in parts], np.float64) ** 2
    w = (n / n.sum()).reshape((-1,) + (1,) * (mean.ndim - 1))
    total = (w * mean).sum(0)
    pooled = (w * (var + (mean - total) ** 2)).sum(0)
    return {"min": np.min([p["min"] for p in parts], 0).tolist(), "max": np.max([p["max"] for p in parts], 0).tolist(),
            "mean": total.tolist(), "std": np.sqrt(pooled).tolist(), "count": [int(n.sum())]}


def _tasks_table(texts: list[str]) -> pa.Table:
    """meta/tasks.parquet as pandas writes it (LeRobot reads it with pandas: the text is the index)."""
    pandas_meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "str",
                            "metadata": {"encoding": "UTF-8"}}],
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
                     "metadata": None},
                    {"name": None, "field_name": "__index_level_0__", "pandas_type": "object", "numpy_type": "str",
                     "metadata": None}],
        "attributes": {}, "creator": {"library": "pyarrow", "version": pa.__version__},
    }
    table = pa.table({"task_index": pa.array(range(len(texts)), pa.int64()),
                      "__index_level_0__": pa.array(texts, pa.large_string())})
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


class DatasetWriter:
    """Append demonstration episodes to a dataset at `root`, creating or resuming it.

    fps: control rate [Hz] (20 for the G1); target_dim: width of the optional
    per-step pretraining targets (0 = none). Resuming a dataset with a different fps
    or target_dim raises `DatasetError`.
    """

    def __init__(self, root: str | Path, fps: float = CONTROL_HZ, target_dim: int = 0, tcp: bool = False):
        self.root = Path(root)
        if target_dim < 0:
            raise ValueError(f"target_dim must be >= 0; got {target_dim}")
        if float(fps) != int(fps) or fps <= 0:
            raise ValueError(f"fps must be a positive whole number (LeRobot's info keeps an int); got {fps}")
        self._rows: list[dict] = []  # every column of meta/episodes, stats included
        if (self.root / "meta" / "info.json").exists():
            info = _read_info(self.root)
            if (float(info["fps"]) != float(fps) or int(info["target_dim"]) != target_dim
                    or bool(info["tcp"]) != tcp):
                raise DatasetError(
                    f"cannot resume {self.root}: it has fps {float(info['fps'])}, target_dim {info['target_dim']} and "
                    f"tcp {info['tcp']}, the writer was given fps {float(fps)}, target_dim {target_dim} and tcp {tcp}"
                )
            _read_episodes(self.root)  # checked
            path = self.root / EPISODES_PATH
            if path.exists():
                self._rows = pq.read_table(path).to_pylist()
        self._episodes = [_episode_meta(r, str(self.root / EPISODES_PATH)) for r in self._rows]
        self.fps = int(fps)
        self.target_dim = int(target_dim)
        self.tcp = bool(tcp)
        self._write_meta()

    @property
    def num_episodes(self) -> int:
        """Episodes already in the dataset (the next episode gets this index)."""
        return len(self._episodes)

    @property
    def episodes(self) -> list[EpisodeMeta]:
        """Meta of the episodes written so far."""
        return list(self._episodes)

    def has_episode(self, index: int) -> bool:
        """True if episode `index` is complete on disk (lets a generator skip it on resume)."""
        return 0 <= index < len(self._episodes)

    def add_episode(self, steps: Mapping[str, np.ndarray], instruction: str, route: tuple[int, int] | list[int],
                    task: str, frame_offset: int = 0) -> int:
        """Write one episode atomically and return its index.

        steps: per-step arrays over T >= 2 steps — `ego`, `left_wrist`, `right_wrist`
        (T, 64, 64, 3) uint8; `left_state`, `right_state`, `left_action`,
        `right_action` (T, 8) float; and `targets` (T, target_dim) float when the
        dataset has targets; optionally `progress` (T,), the progress labels when the episode is part of a
        longer timeline (a relabelled policy rollout's prefix, a takeover's rest: rising, in [0, 1]; default
        t / (T − 1)). frame_offset: the timeline's step the episode's first step is (the elapsed-steps input
        of a ``time_input`` model counts from the timeline's start; 0 for a whole episode).
        instruction: non-empty str (the episode's LeRobot task text); route: [r_L, r_R] ∈ {[1,0],[0,1],[1,1]};
        task: a name in `TASK_NAMES`.
        """
        if not isinstance(instruction, str) or not instruction.strip():
            raise DatasetError(f"instruction must be a non-empty str; got {instruction!r}")
        route_t = (int(route[0]), int(route[1]))
        if route_t not in ROUTE_CLASSES:
            raise DatasetError(f"route must be one of [1, 0], [0, 1], [1, 1]; got {list(route_t)}")
        if task not in TASK_NAMES:
            raise DatasetError(f"unknown task {task!r}; valid tasks: {list(TASK_NAMES)}")
        length = self._check_steps(steps)
        if not (isinstance(frame_offset, (int, np.integer)) and frame_offset >= 0):
            raise DatasetError(f"frame_offset must be an int >= 0; got {frame_offset!r}")
        index = len(self._episodes)
        texts = self._task_texts()
        text_index = texts.index(instruction) if instruction in texts else len(texts)
        start = sum(m.length for m in self._episodes)
        arrays = self._arrays(steps, length, index, start, text_index)
        cols = self._columns(steps, arrays)
        chunk, file = divmod(index, CHUNKS_SIZE)
        table = pa.table(cols).replace_schema_metadata({b"huggingface": _hf_features(self.features)})
        _atomic_write_bytes(self.root / DATA_PATH.format(chunk_index=chunk, file_index=file), _parquet_bytes(table))
        row = {"episode_index": index, "tasks": [instruction], "length": length, "data/chunk_index": chunk,
               "data/file_index": file, "dataset_from_index": start, "dataset_to_index": start + length,
               "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
               "taoda/task": task, "taoda/route": list(route_t)}
        end = float(arrays["progress"][-1, 0])
        row["taoda/progress_end"] = end  # every row (meta/episodes takes its columns from the first)
        row["taoda/frame_offset"] = int(frame_offset)
        for name, f in self.features.items():
            st = _image_stats(np.asarray(steps[name.rsplit(".", 1)[1]])) if f["dtype"] == "image" else _stats(arrays[name])
            row.update({f"stats/{name}/{k}": v for k, v in st.items()})
        self._rows.append(row)
        self._episodes.append(EpisodeMeta(index, length, instruction, route_t, task, TASK_NAMES.index(task),
                                          min(end, 1.0), int(frame_offset)))
        self._write_meta()
        return index

    @property
    def features(self) -> dict[str, dict]:
        return feature_schema(self.target_dim, self.tcp)

    def _task_texts(self) -> list[str]:
        """meta/tasks.parquet's texts in order of first use (LeRobot's task_index is a row of it)."""
        out: list[str] = []
        for m in self._episodes:
            if m.instruction not in out:
                out.append(m.instruction)
        return out

    def _check_steps(self, steps: Mapping[str, np.ndarray]) -> int:
        need = [*VIEW_KEYS, "left_state", "right_state", "left_action", "right_action"]
        if self.target_dim > 0:
            need.append("targets")
        if self.tcp:
            need += ["left_tcp_state", "right_tcp_state", "left_tcp_action", "right_tcp_action"]
        missing = [k for k in need if k not in steps]
        if missing:
            raise DatasetError(f"episode is missing per-step arrays: {missing}")
        length = int(np.asarray(steps["left_state"]).shape[0])
        if length < 2:
            raise DatasetError(f"an episode needs at least 2 steps; got {length}")
        for k in VIEW_KEYS:
            a = np.asarray(steps[k])
            if a.shape != (length, IMAGE_SIZE, IMAGE_SIZE, 3) or a.dtype != np.uint8:
                raise DatasetError(f"{k} must be ({length}, {IMAGE_SIZE}, {IMAGE_SIZE}, 3) uint8; got {a.shape} {a.dtype}")
        for k, dim in [("left_state", 8), ("right_state", 8), ("left_action", 8), ("right_action", 8),
                       ("targets", self.target_dim), ("left_tcp_state", TCP_STATE_DIM),
                       ("right_tcp_state", TCP_STATE_DIM), ("left_tcp_action", TCP_ACTION_DIM),
                       ("right_tcp_action", TCP_ACTION_DIM)]:
            if k not in need:
                continue
            a = np.asarray(steps[k])
            if a.shape != (length, dim):
                raise DatasetError(f"{k} must have shape ({length}, {dim}); got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise DatasetError(f"{k} contains non-finite values")
        if "progress" in steps:
            p = np.asarray(steps["progress"], dtype=np.float64)
            if p.shape not in ((length,), (length, 1)) or not np.all(np.isfinite(p)):
                raise DatasetError(f"progress must be {length} finite values; got shape {p.shape}")
            p = p.reshape(length)
            if p[0] < 0.0 or np.any(np.diff(p) <= 0) or p[-1] > 1.0:
                raise DatasetError("progress must start at 0 or more, rise at every step and end at most 1")
        return length

    def _arrays(self, steps: Mapping[str, np.ndarray], length: int, index: int, start: int,
                text_index: int) -> dict[str, np.ndarray]:
        """Every non-image feature of the episode as a (T, width) array."""

        def cat(*parts: str) -> np.ndarray:
            return np.concatenate([np.asarray(steps[p], dtype=np.float32) for p in parts], axis=1)

        out = {STATE_COLUMN: cat("left_state", "right_state"), ACTION_COLUMN: cat("left_action", "right_action")}
        if self.tcp:
            out[TCP_STATE_COLUMN] = cat("left_tcp_state", "right_tcp_state")
            out[TCP_ACTION_COLUMN] = cat("left_tcp_action", "right_tcp_action")
        if self.target_dim > 0:
            out[TARGET_COLUMN] = cat("targets")
        out["progress"] = (progress_labels(length) if "progress" not in steps
                           else np.asarray(steps["progress"], np.float32).reshape(length))[:, None]
        out["timestamp"] = (np.arange(length, dtype=np.float32) / np.float32(self.fps))[:, None]
        out["frame_index"] = np.arange(length, dtype=np.int64)[:, None]
        out["episode_index"] = np.full((length, 1), index, dtype=np.int64)
        out["index"] = np.arange(start, start + length, dtype=np.int64)[:, None]
        out["task_index"] = np.full((length, 1), text_index, dtype=np.int64)
        return out

    def _columns(self, steps: Mapping[str, np.ndarray], arrays: Mapping[str, np.ndarray]) -> dict[str, pa.Array]:
        cols: dict[str, pa.Array] = {}
        image = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
        for k, col in IMAGE_COLUMNS.items():
            cols[col] = pa.array([{"bytes": b, "path": None} for b in _encode_frames(np.asarray(steps[k]))], type=image)
        for name, a in arrays.items():
            if self.features[name]["shape"] == [1]:  # LeRobot keeps a feature of shape (1,) as a scalar column
                cols[name] = pa.array(a[:, 0])
            else:
                cols[name] = pa.FixedSizeListArray.from_arrays(pa.array(a.reshape(-1), type=pa.float32()), a.shape[1])
        return {name: cols[name] for name in self.features}

    def _write_meta(self) -> None:
        texts = self._task_texts()
        if self._rows:
            _atomic_write_bytes(self.root / EPISODES_PATH, _parquet_bytes(pa.Table.from_pylist(self._rows)))
            stats = {name: _aggregate([{k: r[f"stats/{name}/{k}"] for k in ("min", "max", "mean", "std", "count")}
                                       for r in self._rows]) for name in self.features}
            _atomic_write_bytes(self.root / "meta" / "stats.json", (json.dumps(stats, indent=1) + "\n").encode())
        _atomic_write_bytes(self.root / TASKS_PATH, _parquet_bytes(_tasks_table(texts)))
        n = len(self._episodes)
        info = {
            "codebase_version": CODEBASE_VERSION, "robot_type": "g1", "total_episodes": n,
            "total_frames": sum(m.length for m in self._episodes), "total_tasks": len(texts),
            "chunks_size": CHUNKS_SIZE, "data_files_size_in_mb": DATA_FILE_SIZE_MB, "video_files_size_in_mb": 200,
            "fps": self.fps, "splits": {"train": f"0:{n}"} if n else {}, "data_path": DATA_PATH, "video_path": None,
            "features": self.features,
        }
        _atomic_write_bytes(self.root / "meta" / "info.json", (json.dumps(info, indent=2) + "\n").encode())


class DemoDataset:
    """Read-only view of a dataset written by `DatasetWriter`.

    Meta is read and checked on construction; episodes are decoded on demand with
    `episode(i)` (each check of its parquet against the schema raises `DatasetError`).
    """

    def __init__(self, root: str | Path, limit: int | None = None, exclude_tasks: tuple[str, ...] = ()):
        self.root = Path(root)
        self.info = _read_info(self.root)
        path = self.root / EPISODES_PATH
        self._rows = _read_episodes(self.root)
        self.episodes = [_episode_meta(d, str(path)) for d in self._rows]
        if int(self.info["total_episodes"]) != len(self.episodes):
            raise DatasetError(f"{self.root / 'meta' / 'info.json'} says {self.info['total_episodes']} episodes "
                               f"but {path} lists {len(self.episodes)}")
        if limit is not None:  # the first `limit` episodes only (a dataset as it stood earlier)
            if not 0 < limit <= len(self.episodes):
                raise DatasetError(f"{self.root}: cannot take the first {limit} episodes of {len(self.episodes)}")
            self.episodes = self.episodes[:limit]
        # The episodes of these tasks are left out (a task re-recorded elsewhere); the rest are numbered
        # 0.. in order, each still read from its own file.
        unknown = [t for t in exclude_tasks if t not in TASK_NAMES]
        if unknown:
            raise DatasetError(f"{self.root}: cannot leave out unknown task(s) {unknown}; valid tasks: {list(TASK_NAMES)}")
        kept = [m for m in self.episodes if m.task not in exclude_tasks]
        if exclude_tasks and not kept:
            raise DatasetError(f"{self.root}: leaving out {list(exclude_tasks)} leaves no episode")
        self._files = [m.episode_index for m in kept]  # each kept episode's row of meta/episodes
        self.episodes = [replace(m, episode_index=j) for j, m in enumerate(kept)]
        self.fps = float(self.info["fps"])
        self.target_dim = int(self.info["target_dim"])
        self.tcp = bool(self.info["tcp"])

    def __len__(self) -> int:
        return len(self.episodes)

    @property
    def num_frames(self) -> int:
        """Total control steps over all episodes."""
        return sum(m.length for m in self.episodes)

    def split(self, seed: int, held_out_fraction: float = 0.1) -> tuple[list[int], list[int]]:
        """Trajectory-level split (paper: 10% held out): (train ids, held-out ids), sorted.

        Deterministic in `seed`; at least one episode is held out when there are two or
        more and held_out_fraction > 0.
        """
        if not (0.0 <= held_out_fraction < 1.0):
            raise ValueError(f"held_out_fraction must be in [0, 1); got {held_out_fraction}")
        n = len(self.episodes)
        perm = np.random.default_rng(seed).permutation(n)
        n_held = int(round(n * held_out_fraction))
        if held_out_fraction > 0 and n >= 2:
            n_held = max(1, n_held)
        n_held = min(n_held, max(0, n - 1))
        return sorted(int(i) for i in perm[n_held:]), sorted(int(i) for i in perm[:n_held])

    def episode_path(self, index: int) -> Path:
        """Parquet path of the file that holds episode `index`."""
        row = self._rows[self._files[index]]
        return self.root / DATA_PATH.format(chunk_index=row["data/chunk_index"], file_index=row["data/file_index"])

    def episode_key(self, index: int) -> str:
        """What episode `index` stands for, stable across dataset lists: its data file (resolved), its row
        of meta/episodes (a file LeRobot packed holds several) and its length."""
        return f"{self.episode_path(index).resolve()}#{self._files[index]}#{self.episodes[index].length}"

    def episode(self, index: int, images: bool = True, image_frames: np.ndarray | None = None) -> Episode:
        """Load and decode episode `index` (images skipped if `images` is False).

        image_frames: decode only these steps' views (``images`` then holds len(image_frames) frames);
        decoding is most of the cost of reading an episode."""
        if not 0 <= index < len(self.episodes):
            raise DatasetError(f"episode {index} out of range: dataset has {len(self.episodes)} episodes")
        meta = self.episodes[index]
        own = self._files[index]
        path = self.episode_path(index)
        want = feature_schema(self.target_dim, self.tcp)
        columns = [c for c in want if images or c not in IMAGE_COLUMNS.values()]
        try:
            table = pq.read_table(path)
        except FileNotFoundError:
            raise DatasetError(f"episode {index}: data file is missing: {path}") from None
        except (pa.ArrowInvalid, OSError) as exc:
            raise DatasetError(f"episode {index}: corrupt parquet file {path} ({exc})") from None
        have = set(table.column_names)
        if set(want) != have:
            raise DatasetError(f"episode {index}: {path} columns do not match meta/info.json: "
                               f"missing {sorted(set(want) - have)}, unexpected {sorted(have - set(want))}")
        ep_col = table.column("episode_index").to_numpy()
        if not (ep_col == own).all():  # a file LeRobot packed with several episodes: this one's rows
            table = table.filter(pa.array(ep_col == own))
        table = table.select(columns)
        if table.num_rows != meta.length:
            raise DatasetError(f"episode {index}: {path} has {table.num_rows} rows, "
                               f"meta/episodes says {meta.length}")

        def vec(col: str, dim: int) -> np.ndarray:
            arr = table.column(col).combine_chunks()
            flat = (arr.flatten() if pa.types.is_list(arr.type) or pa.types.is_fixed_size_list(arr.type) else arr)
            flat = flat.to_numpy(zero_copy_only=False).astype(np.float32)
            if flat.size != meta.length * dim:
                raise DatasetError(f"episode {index}: column {col} has width {flat.size // max(meta.length, 1)}, expected {dim}")
            return flat.reshape(meta.length, dim)

        imgs: dict[str, np.ndarray] = {}
        if images:
            for k, col in IMAGE_COLUMNS.items():
                frames = []
                column = table.column(col).combine_chunks().field("bytes")
                rows = range(meta.length) if image_frames is None else [int(t) for t in image_frames]
                for t, b in ((t, column[t].as_py()) for t in rows):
                    try:
                        im = np.asarray(Image.open(io.BytesIO(b)).convert("RGB"))
                    except Exception as exc:  # PIL raises many types on bad bytes
                        raise DatasetError(f"episode {index}: {col} at step {t} is not a readable PNG ({exc})") from None
                    if im.shape != (IMAGE_SIZE, IMAGE_SIZE, 3):
                        raise DatasetError(f"episode {index}: {col} at step {t} has shape {im.shape}, "
                                           f"expected ({IMAGE_SIZE}, {IMAGE_SIZE}, 3)")
                    frames.append(im)
                imgs[k] = np.stack(frames)
        state, action = vec(STATE_COLUMN, 2 * STATE_DIM), vec(ACTION_COLUMN, 2 * STATE_DIM)
        tcp_state = tcp_action = None
        if self.tcp:
            ts, ta = vec(TCP_STATE_COLUMN, 2 * TCP_STATE_DIM), vec(TCP_ACTION_COLUMN, 2 * TCP_ACTION_DIM)
            tcp_state = {"left": ts[:, :TCP_STATE_DIM], "right": ts[:, TCP_STATE_DIM:]}
            tcp_action = {"left": ta[:, :TCP_ACTION_DIM], "right": ta[:, TCP_ACTION_DIM:]}
        return Episode(
            meta=meta, images=imgs,
            left_state=state[:, :STATE_DIM], right_state=state[:, STATE_DIM:],
            left_action=action[:, :STATE_DIM], right_action=action[:, STATE_DIM:],
            progress=table.column("progress").to_numpy().astype(np.float32),
            targets=vec(TARGET_COLUMN, self.target_dim) if self.target_dim > 0 else None,
            tcp_state=tcp_state, tcp_action=tcp_action,
        )


class DemoDatasets(DemoDataset):
    """Several datasets read as one (e.g. the shards that parallel `taoda demos` processes wrote).

    Episodes are numbered in order: the first dataset's, then the next one's. Every dataset
    must share fps, target width and columns.
    """

    def __init__(self, roots: list[str | Path]):  # noqa: D107 - DemoDataset's state, built from parts
        if not roots:
            raise DatasetError("no dataset given")
        self.parts = [_open_one(r) for r in roots]
        first = self.parts[0]
        for p in self.parts[1:]:
            if (p.fps, p.target_dim, p.tcp) != (first.fps, first.target_dim, first.tcp):
                raise DatasetError(f"datasets {first.root} and {p.root} differ in fps, target_dim or tcp columns")
        self.root = first.root
        self.info = first.info
        self.fps, self.target_dim, self.tcp = first.fps, first.target_dim, first.tcp
        self._where: list[tuple[DemoDataset, int]] = []
        self.episodes = []
        for p in self.parts:
            for m in p.episodes:
                self.episodes.append(EpisodeMeta(len(self._where), m.length, m.instruction, m.route, m.task,
                                                 m.task_index, m.progress_end, m.frame_offset))
                self._where.append((p, m.episode_index))

    def episode_path(self, index: int) -> Path:
        part, i = self._where[index]
        return part.episode_path(i)

    def episode_key(self, index: int) -> str:
        part, i = self._where[index]
        return part.episode_key(i)

    def episode(self, index: int, images: bool = True, image_frames: np.ndarray | None = None) -> Episode:
        if not 0 <= index < len(self.episodes):
            raise DatasetError(f"episode {index} out of range: datasets have {len(self.episodes)} episodes")
        part, i = self._where[index]
        ep = part.episode(i, images, image_frames)
        return Episode(self.episodes[index], ep.images, ep.left_state, ep.right_state, ep.left_action, ep.right_action,
                       ep.progress, ep.targets, ep.tcp_state, ep.tcp_action)


def _open_one(spec: str | Path) -> DemoDataset:
    """``DIR``, ``DIR:N`` (its first N episodes), either followed by ``!TASK`` for each task whose
    episodes are left out (``out/demos:685!tea_pouring``: a task re-recorded in another dataset)."""
    text, *exclude = str(spec).split("!")
    head, sep, tail = text.rpartition(":")
    if sep and tail.isdigit() and head:
        return DemoDataset(head, limit=int(tail), exclude_tasks=tuple(exclude))
    return DemoDataset(text, exclude_tasks=tuple(exclude))


def open_dataset(spec: str | Path | list) -> DemoDataset:
    """A dataset from a directory, a comma-separated list of directories, or a list of them; an entry
    ``DIR:N`` takes the first N episodes of DIR (a recipe that used a dataset as it stood earlier),
    ``DIR!TASK`` (or ``DIR:N!TASK!TASK``) leaves those tasks' episodes out."""
    roots = spec if isinstance(spec, (list, tuple)) else [r for r in str(spec).split(",") if r]
    return _open_one(roots[0]) if len(roots) == 1 else DemoDatasets(list(roots))
