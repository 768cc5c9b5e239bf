"""Demonstration dataset: on-disk format, writer and loader.

Format "taoda-v1" (format_version 2) follows the LeRobot v2 dataset layout without
videos (images as PNG bytes inside parquet, as LeRobot does for image features)::

    <root>/
      meta/info.json          format + feature schema + totals (see below)
      meta/episodes.jsonl     one line per episode: {"episode_index", "length",
                              "instruction", "route": [r_L, r_R], "task",
                              "task_index", "tasks": [instruction]}
      meta/tasks.jsonl        one line per task: {"task_index", "task"}; task_index is
                              the index in `taoda_policy.constants.TASK_NAMES`
      data/chunk-000/episode_000000.parquet   one row per control step

`meta/info.json` holds `codebase_version` ("taoda-v1"), `format_version` (1),
`robot_type` ("g1"), `fps` (control rate [Hz], 20), `total_episodes`,
`total_frames`, `total_tasks`, `chunks_size` (episodes per data chunk, 1000),
`data_path` (the template of the parquet path), `target_dim` (width of the optional
pretraining targets, 0 = none), `tcp` (whether the task-space columns are present) and
`features`: name → {"dtype", "shape", "names"?}.

Per-step columns of an episode parquet (T rows, step t = 0..T-1):

| column | dtype / shape | meaning |
|---|---|---|
| observation.images.ego / .left_wrist / .right_wrist | binary (PNG of (64, 64, 3) uint8 RGB) | the three views |
| observation.state.left / .right | float32 (8,) | 7 joint angles [rad] + gripper opening [0, 1] |
| action.left / .right | float32 (8,) | 7 absolute joint targets [rad] + gripper command [0, 1] |
| observation.state.tcp.left / .right | float32 (9,), only if tcp | TCP pose in the torso frame: position [m] + first two rotation-matrix columns |
| action.tcp.left / .right | float32 (10,), only if tcp | the TCP pose the joint targets put the hand at (9) + gripper command |
| observation.targets | float32 (target_dim,), only if target_dim > 0 | simulator-provided pretraining targets (e.g. object / end-effector positions in the camera frame [m]) |
| progress | float32 | t / (T − 1) ∈ [0, 1], normalised trajectory time |
| timestamp | float32 | t / fps [s] |
| frame_index, episode_index, index, task_index | int64 | step in episode, episode, global step, task id |

Writes are atomic per file: a file is written to `<name>.tmp` then renamed, parquet
first, then `episodes.jsonl`, then `info.json`. The writer resumes an existing dataset:
`meta/episodes.jsonl` is the truth; it rewrites `info.json` totals from it, so a crash
between the renames leaves a readable dataset (an orphan parquet is overwritten by the
next episode of the same index).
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

CODEBASE_VERSION = "taoda-v1"
FORMAT_VERSION = 2
CHUNKS_SIZE = 1000
DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"

IMAGE_COLUMNS = {k: f"observation.images.{k}" for k in VIEW_KEYS}
STATE_COLUMNS = {"left": "observation.state.left", "right": "observation.state.right"}
ACTION_COLUMNS = {"left": "action.left", "right": "action.right"}
TARGET_COLUMN = "observation.targets"
TCP_STATE_COLUMNS = {"left": "observation.state.tcp.left", "right": "observation.state.tcp.right"}
TCP_ACTION_COLUMNS = {"left": "action.tcp.left", "right": "action.tcp.right"}
TCP_STATE_DIM = 9  # TCP position [m] + 6-D rotation, torso frame
TCP_ACTION_DIM = 10  # commanded TCP pose (9) + gripper command
_JOINT_NAMES = [f"joint_{i}" for i in range(7)] + ["gripper"]


def feature_schema(target_dim: int, tcp: bool = False) -> dict[str, dict]:
    """The `features` entry of meta/info.json for a dataset with `target_dim` targets (and TCP columns)."""
    feats: dict[str, dict] = {}
    for col in IMAGE_COLUMNS.values():
        feats[col] = {"dtype": "image", "shape": [IMAGE_SIZE, IMAGE_SIZE, 3], "names": ["height", "width", "channel"]}
    for col in (*STATE_COLUMNS.values(), *ACTION_COLUMNS.values()):
        feats[col] = {"dtype": "float32", "shape": [STATE_DIM], "names": _JOINT_NAMES}
    if tcp:
        for col in TCP_STATE_COLUMNS.values():
            feats[col] = {"dtype": "float32", "shape": [TCP_STATE_DIM]}
        for col in TCP_ACTION_COLUMNS.values():
            feats[col] = {"dtype": "float32", "shape": [TCP_ACTION_DIM]}
    if target_dim > 0:
        feats[TARGET_COLUMN] = {"dtype": "float32", "shape": [target_dim]}
    feats["progress"] = {"dtype": "float32", "shape": [1]}
    feats["timestamp"] = {"dtype": "float32", "shape": [1]}
    for col in ("frame_index", "episode_index", "index", "task_index"):
        feats[col] = {"dtype": "int64", "shape": [1]}
    return feats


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
    """One line of meta/episodes.jsonl."""

    episode_index: int
    length: int  # T [steps]
    instruction: str
    route: tuple[int, int]  # (r_L, r_R)
    task: str  # a name in TASK_NAMES
    task_index: int

    def to_json(self) -> dict:
        return {"episode_index": self.episode_index, "length": self.length, "instruction": self.instruction,
                "route": list(self.route), "task": self.task, "task_index": self.task_index,
                "tasks": [self.instruction]}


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
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _encode_png(img: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(img, mode="RGB").save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def _read_jsonl(path: Path) -> list[dict]:
    out = []
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise DatasetError(f"dataset file is missing: {path}") from None
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{path} line {n} is not valid JSON: {exc.msg}") from None
    return out


def _read_info(root: Path) -> dict:
    path = root / "meta" / "info.json"
    try:
        info = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"not a TAO-DA dataset: {path} is missing") from None
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path} is not valid JSON: {exc.msg}") from None
    if info.get("codebase_version") != CODEBASE_VERSION or info.get("format_version") != FORMAT_VERSION:
        raise DatasetError(
            f"{path}: unsupported dataset format {info.get('codebase_version')!r} version "
            f"{info.get('format_version')!r}; expected {CODEBASE_VERSION!r} version {FORMAT_VERSION}"
        )
    for key in ("fps", "target_dim", "features", "total_episodes"):
        if key not in info:
            raise DatasetError(f"{path} is missing key {key!r}")
    if info["features"] != feature_schema(int(info["target_dim"]), bool(info.get("tcp", False))):
        raise DatasetError(f"{path}: feature schema does not match format {CODEBASE_VERSION} "
                           f"with target_dim {info['target_dim']}")
    return info


def _episode_meta(d: dict, where: str) -> EpisodeMeta:
    try:
        meta = EpisodeMeta(int(d["episode_index"]), int(d["length"]), str(d["instruction"]),
                           (int(d["route"][0]), int(d["route"][1])), str(d["task"]), int(d["task_index"]))
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise DatasetError(f"{where}: malformed episode entry {d!r} ({type(exc).__name__}: {exc})") from None
    if meta.route not in ROUTE_CLASSES:
        raise DatasetError(f"{where}: episode {meta.episode_index} has invalid route {list(meta.route)}")
    return meta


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
        if (self.root / "meta" / "info.json").exists():
            info = _read_info(self.root)
            if (float(info["fps"]) != float(fps) or int(info["target_dim"]) != target_dim
                    or bool(info.get("tcp", False)) != tcp):
                raise DatasetError(
                    f"cannot resume {self.root}: it has fps {info['fps']}, target_dim {info['target_dim']} and "
                    f"tcp {info.get('tcp', False)}, the writer was given fps {fps}, target_dim {target_dim} and tcp {tcp}"
                )
            path = self.root / "meta" / "episodes.jsonl"
            self._episodes = [_episode_meta(d, str(path)) for d in _read_jsonl(path)] if path.exists() else []
            for i, m in enumerate(self._episodes):
                if m.episode_index != i:
                    raise DatasetError(f"{path}: episode {i} is listed with index {m.episode_index}")
        else:
            self._episodes = []
        self.fps = float(fps)
        self.target_dim = int(target_dim)
        self.tcp = bool(tcp)
        (self.root / "meta").mkdir(parents=True, exist_ok=True)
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
                    task: str) -> int:
        """Write one episode atomically and return its index.

        steps: per-step arrays over T >= 2 steps — `ego`, `left_wrist`, `right_wrist`
        (T, 64, 64, 3) uint8; `left_state`, `right_state`, `left_action`,
        `right_action` (T, 8) float; and `targets` (T, target_dim) float when the
        dataset has targets. instruction: non-empty str; route: [r_L, r_R] ∈
        {[1,0],[0,1],[1,1]}; task: a name in `TASK_NAMES`.
        """
        if not isinstance(instruction, str) or not instruction.strip():
            raise DatasetError(f"instruction must be a non-empty str; got {instruction!r}")
        route_t = (int(route[0]), int(route[1]))
        if route_t not in ROUTE_CLASSES:
            raise DatasetError(f"route must be one of [1, 0], [0, 1], [1, 1]; got {list(route_t)}")
        if task not in TASK_NAMES:
            raise DatasetError(f"unknown task {task!r}; valid tasks: {list(TASK_NAMES)}")
        length = self._check_steps(steps)
        index = len(self._episodes)
        task_index = TASK_NAMES.index(task)
        table = self._table(steps, length, index, task_index)
        path = self.root / DATA_PATH.format(episode_chunk=index // CHUNKS_SIZE, episode_index=index)
        path.parent.mkdir(parents=True, exist_ok=True)
        buf = pa.BufferOutputStream()
        pq.write_table(table, buf)
        _atomic_write_bytes(path, buf.getvalue().to_pybytes())
        self._episodes.append(EpisodeMeta(index, length, instruction, route_t, task, task_index))
        self._write_meta()
        return index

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
        return length

    def _table(self, steps: Mapping[str, np.ndarray], length: int, index: int, task_index: int) -> pa.Table:
        start = sum(m.length for m in self._episodes)
        cols: dict[str, pa.Array] = {}
        for k, col in IMAGE_COLUMNS.items():
            cols[col] = pa.array([_encode_png(im) for im in np.asarray(steps[k])], type=pa.binary())

        def vec(a: np.ndarray, dim: int) -> pa.Array:
            flat = pa.array(np.asarray(a, dtype=np.float32).reshape(-1), type=pa.float32())
            return pa.FixedSizeListArray.from_arrays(flat, dim)

        cols[STATE_COLUMNS["left"]] = vec(steps["left_state"], 8)
        cols[STATE_COLUMNS["right"]] = vec(steps["right_state"], 8)
        cols[ACTION_COLUMNS["left"]] = vec(steps["left_action"], 8)
        cols[ACTION_COLUMNS["right"]] = vec(steps["right_action"], 8)
        if self.tcp:
            for side in ("left", "right"):
                cols[TCP_STATE_COLUMNS[side]] = vec(steps[f"{side}_tcp_state"], TCP_STATE_DIM)
                cols[TCP_ACTION_COLUMNS[side]] = vec(steps[f"{side}_tcp_action"], TCP_ACTION_DIM)
        if self.target_dim > 0:
            cols[TARGET_COLUMN] = vec(steps["targets"], self.target_dim)
        cols["progress"] = pa.array(progress_labels(length), type=pa.float32())
        cols["timestamp"] = pa.array(np.arange(length, dtype=np.float32) / np.float32(self.fps), type=pa.float32())
        cols["frame_index"] = pa.array(np.arange(length, dtype=np.int64))
        cols["episode_index"] = pa.array(np.full(length, index, dtype=np.int64))
        cols["index"] = pa.array(np.arange(start, start + length, dtype=np.int64))
        cols["task_index"] = pa.array(np.full(length, task_index, dtype=np.int64))
        return pa.table(cols)

    def _write_meta(self) -> None:
        meta = self.root / "meta"
        lines = "".join(json.dumps(m.to_json()) + "\n" for m in self._episodes)
        _atomic_write_bytes(meta / "episodes.jsonl", lines.encode())
        tasks = "".join(json.dumps({"task_index": i, "task": t}) + "\n" for i, t in enumerate(TASK_NAMES))
        _atomic_write_bytes(meta / "tasks.jsonl", tasks.encode())
        info = {
            "codebase_version": CODEBASE_VERSION, "format_version": FORMAT_VERSION, "robot_type": "g1",
            "fps": self.fps, "total_episodes": len(self._episodes),
            "total_frames": sum(m.length for m in self._episodes), "total_tasks": len(TASK_NAMES),
            "chunks_size": CHUNKS_SIZE, "data_path": DATA_PATH, "target_dim": self.target_dim, "tcp": self.tcp,
            "features": feature_schema(self.target_dim, self.tcp),
        }
        _atomic_write_bytes(meta / "info.json", (json.dumps(info, indent=2) + "\n").encode())


class DemoDataset:
    """Read-only view of a dataset written by `DatasetWriter`.

    Meta is read and checked on construction; episodes are decoded on demand with
    `episode(i)` (each check of its parquet against the schema raises `DatasetError`).
    """

    def __init__(self, root: str | Path, limit: int | None = None, exclude_tasks: tuple[str, ...] = ()):
        self.root = Path(root)
        self.info = _read_info(self.root)
        path = self.root / "meta" / "episodes.jsonl"
        self.episodes = [_episode_meta(d, str(path)) for d in _read_jsonl(path)]
        for i, m in enumerate(self.episodes):
            if m.episode_index != i:
                raise DatasetError(f"{path}: episode {i} is listed with index {m.episode_index}")
            if m.task not in TASK_NAMES or TASK_NAMES.index(m.task) != m.task_index:
                raise DatasetError(f"{path}: episode {i} has task {m.task!r} with index {m.task_index}")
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
        self._files = [m.episode_index for m in kept]  # each kept episode's own file
        self.episodes = [replace(m, episode_index=j) for j, m in enumerate(kept)]
        self.fps = float(self.info["fps"])
        self.target_dim = int(self.info["target_dim"])
        self.tcp = bool(self.info.get("tcp", False))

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
        """Parquet path of episode `index`."""
        f = self._files[index]
        return self.root / DATA_PATH.format(episode_chunk=f // CHUNKS_SIZE, episode_index=f)

    def episode(self, index: int, images: bool = True, image_frames: np.ndarray | None = None) -> Episode:
        """Load and decode episode `index` (images skipped if `images` is False).

        image_frames: decode only these steps' views (``images`` then holds len(image_frames) frames);
        decoding is most of the cost of reading an episode."""
        if not 0 <= index < len(self.episodes):
            raise DatasetError(f"episode {index} out of range: dataset has {len(self.episodes)} episodes")
        meta = self.episodes[index]
        path = self.episode_path(index)
        try:
            table = pq.read_table(path)
        except FileNotFoundError:
            raise DatasetError(f"episode {index}: data file is missing: {path}") from None
        except (pa.ArrowInvalid, OSError) as exc:
            raise DatasetError(f"episode {index}: corrupt parquet file {path} ({exc})") from None
        want = set(feature_schema(self.target_dim, self.tcp))
        have = set(table.column_names)
        if want != have:
            raise DatasetError(f"episode {index}: {path} columns do not match meta/info.json: "
                               f"missing {sorted(want - have)}, unexpected {sorted(have - want)}")
        if table.num_rows != meta.length:
            raise DatasetError(f"episode {index}: {path} has {table.num_rows} rows, "
                               f"meta/episodes.jsonl says {meta.length}")

        def vec(col: str, dim: int) -> np.ndarray:
            arr = table.column(col).combine_chunks()
            flat = arr.flatten().to_numpy(zero_copy_only=False).astype(np.float32)
            if flat.size != meta.length * dim:
                raise DatasetError(f"episode {index}: column {col} has width {flat.size // max(meta.length, 1)}, expected {dim}")
            return flat.reshape(meta.length, dim)

        imgs: dict[str, np.ndarray] = {}
        if images:
            for k, col in IMAGE_COLUMNS.items():
                frames = []
                column = table.column(col)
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
        return Episode(
            meta=meta, images=imgs,
            left_state=vec(STATE_COLUMNS["left"], 8), right_state=vec(STATE_COLUMNS["right"], 8),
            left_action=vec(ACTION_COLUMNS["left"], 8), right_action=vec(ACTION_COLUMNS["right"], 8),
            progress=table.column("progress").to_numpy().astype(np.float32),
            targets=vec(TARGET_COLUMN, self.target_dim) if self.target_dim > 0 else None,
            tcp_state={s: vec(c, TCP_STATE_DIM) for s, c in TCP_STATE_COLUMNS.items()} if self.tcp else None,
            tcp_action={s: vec(c, TCP_ACTION_DIM) for s, c in TCP_ACTION_COLUMNS.items()} if self.tcp else None,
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
                                                 m.task_index))
                self._where.append((p, m.episode_index))

    def episode_path(self, index: int) -> Path:
        part, i = self._where[index]
        return part.episode_path(i)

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
