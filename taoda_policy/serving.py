"""A G1 policy served over Zenoh: the policy in one process (or on a GPU host), the simulator in another.

The server answers Zenoh queries on three keys under ``taoda/policy/<name>``::

    .../info    → JSON {"name", "exec_steps", "horizon", "space"}                     (no payload)
    .../reset   → JSON {"ok": true}              query attachment JSON {"client", "seed"}
    .../act     → chunk arrays (safetensors)     query payload: the observation's arrays (safetensors),
                                                 attachment JSON {"client", "instruction"}
                  reply attachment JSON {"route": [l, r], "route_source", "progress", "space"}

Arrays travel as safetensors bytes (no pickle: a server never runs code it is sent). Each client
(one robot of one trial: ``client`` names it) gets its own policy instance on the server, made by
the server's factory, so a robot's held route, progress and noise stream are its own, exactly as
with one in-process instance per robot; ``reset`` carries the episode's seed, so a served TAO-DA
gives the same chunks, bit for bit, as the same checkpoint in process.

A policy's error reaches the client as a reply error and is raised there as
:class:`PolicyServerError` with the server's message; no answer within the timeout is one too.

    taoda serve --checkpoint taoda_policy/checkpoints/dual_tower_tcp --listen tcp/127.0.0.1:7450
    restaurant run smoke --policy g1=zenoh:tcp/127.0.0.1:7450
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import zenoh
from safetensors.numpy import load as load_arrays
from safetensors.numpy import save as save_arrays

from taoda_policy.client import ActionChunk, BasePolicy, policy_exec_steps
from taoda_policy.errors import PolicyError

ROOT = "taoda/policy"
DEFAULT_NAME = "g1"
DEFAULT_TIMEOUT_S = 30.0
MAX_CLIENTS = 1024
"""Policy instances a server keeps (one per client); the oldest is dropped past this."""


class PolicyServerError(PolicyError):
    """No policy server answers, or the served policy failed (its message is kept)."""


def _keys(name: str) -> dict[str, str]:
    if not name or any(c in name for c in "/*$?#"):
        raise PolicyServerError(f"policy server name must be one key segment without '/*$?#', got {name!r}")
    return {k: f"{ROOT}/{name}/{k}" for k in ("info", "reset", "act")}


def open_session(listen: tuple[str, ...] = (), connect: tuple[str, ...] = ()) -> zenoh.Session:
    """A peer on the given endpoints, multicast scouting off (nothing leaves the host unless told)."""
    try:
        c = zenoh.Config()
        c.insert_json5("mode", '"peer"')
        c.insert_json5("scouting/multicast/enabled", "false")
        c.insert_json5("listen/endpoints", json.dumps(list(listen)))
        c.insert_json5("connect/endpoints", json.dumps(list(connect)))
        return zenoh.open(c)
    except Exception as err:  # zenoh raises its own ZError (a bad endpoint, a port in use)
        why = " ".join(str(err).split(" at /")[0].split())  # without the Rust source location
        raise PolicyServerError(f"cannot open a Zenoh session (listen={list(listen)}, connect={list(connect)}): "
                                f"{why}") from None


@dataclass(frozen=True)
class ServerInfo:
    name: str
    exec_steps: int  # chunk steps the robot executes before asking again
    horizon: int  # rows per chunk (informative)
    space: str  # "joint" | "tcp"


class PolicyServer:
    """Serves ``factory()``-made policies (one per client) on a Zenoh session until :meth:`close`.

    Queries are answered one at a time (a lock), in the order Zenoh delivers them.
    """

    def __init__(self, factory: Callable[[], BasePolicy], *, name: str = DEFAULT_NAME,
                 listen: tuple[str, ...] = ("tcp/127.0.0.1:7450",), connect: tuple[str, ...] = (),
                 session: zenoh.Session | None = None) -> None:
        self.factory = factory
        self.name = name
        self._keys = _keys(name)
        probe = factory()
        cfg = getattr(getattr(probe, "model", None), "cfg", None)
        self.info = ServerInfo(name, policy_exec_steps(probe), int(getattr(probe, "horizon", getattr(cfg, "horizon", 16))),
                               str(getattr(cfg, "action_space", getattr(probe, "space", "joint"))))
        self._clients: dict[str, BasePolicy] = {}
        self._lock = threading.Lock()
        self._own = session is None
        self.session = open_session(listen, connect) if session is None else session
        cb = zenoh.handlers.Callback
        self._queryables = [
            self.session.declare_queryable(self._keys["info"], cb(self._on_info, indirect=False)),
            self.session.declare_queryable(self._keys["reset"], cb(self._on_reset, indirect=False)),
            self.session.declare_queryable(self._keys["act"], cb(self._on_act, indirect=False)),
        ]
        self.served = 0  # chunks answered

    # handlers -------------------------------------------------------------------------------
    def _client(self, meta: Mapping) -> BasePolicy:
        cid = str(meta.get("client", ""))
        policy = self._clients.get(cid)
        if policy is None:
            if len(self._clients) >= MAX_CLIENTS:
                self._clients.pop(next(iter(self._clients)))
            policy = self._clients[cid] = self.factory()
        return policy

    def _on_info(self, query: zenoh.Query) -> None:
        query.reply(self._keys["info"], json.dumps(self.info.__dict__).encode())

    def _on_reset(self, query: zenoh.Query) -> None:
        with self._lock:
            try:
                meta = _meta(query.attachment)
                policy = self._client(meta)
                if meta.get("seed") is not None:
                    policy.seed = int(meta["seed"])
                policy.reset()
            except Exception as err:  # noqa: BLE001 - the client gets the message
                query.reply_err(_err(err))
                return
        query.reply(self._keys["reset"], b'{"ok":true}')

    def _on_act(self, query: zenoh.Query) -> None:
        with self._lock:
            try:
                meta = _meta(query.attachment)
                obs = load_arrays(query.payload.to_bytes()) if query.payload is not None else {}
                chunk = self._client(meta).act(obs, str(meta.get("instruction", "")))
                body = save_arrays({"left": np.ascontiguousarray(chunk.left, np.float32),
                                    "right": np.ascontiguousarray(chunk.right, np.float32)})
                att = json.dumps({"route": [int(chunk.route[0]), int(chunk.route[1])],
                                  "route_source": chunk.route_source, "progress": float(chunk.progress),
                                  "space": chunk.space}).encode()
            except Exception as err:  # noqa: BLE001 - the client gets the message
                query.reply_err(_err(err))
                return
            self.served += 1
        query.reply(self._keys["act"], body, attachment=att)

    def close(self) -> None:
        for q in self._queryables:
            q.undeclare()
        self._queryables = []
        if self._own:
            self.session.close()

    def __enter__(self) -> PolicyServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _meta(att) -> dict:
    if att is None:
        return {}
    try:
        out = json.loads(att.to_bytes().decode())
    except (ValueError, UnicodeDecodeError) as err:
        raise PolicyServerError(f"query attachment is not JSON: {err}") from None
    if not isinstance(out, dict):
        raise PolicyServerError("query attachment must be a JSON object")
    return out


def _err(err: Exception) -> bytes:
    return f"{type(err).__name__}: {' '.join(str(err).split())}"[:500].encode()


class RemotePolicy(BasePolicy):
    """A `BasePolicy` whose chunks come from a :class:`PolicyServer` (one instance per robot).

    endpoint: the server's Zenoh endpoint, e.g. ``tcp/127.0.0.1:7450``; client: this robot's name on
    the server (its own policy instance there); ``seed`` is sent with every ``reset``.
    """

    def __init__(self, endpoint: str, *, name: str = DEFAULT_NAME, client: str = "robot",
                 timeout_s: float = DEFAULT_TIMEOUT_S, session: zenoh.Session | None = None) -> None:
        self.endpoint, self.name, self.client, self.timeout_s = endpoint, name, client, float(timeout_s)
        self._keys = _keys(name)
        self._own = session is None
        self.session = open_session(connect=(endpoint,)) if session is None else session
        self.seed = 0
        info = json.loads(self._query("info", None, None)[0].decode())
        self.info = ServerInfo(**info)
        self.exec_steps = self.info.exec_steps

    def _query(self, kind: str, payload: bytes | None, meta: dict | None):
        """One answered query → (payload bytes, attachment bytes or None).

        ``info`` asks again until ``timeout_s`` (a server that is still starting); ``reset`` and
        ``act`` ask once: no answer means the server is gone (Zenoh answers at once when no
        queryable matches), and the robot must not wait on it.
        """
        deadline = time.monotonic() + self.timeout_s
        att = None if meta is None else json.dumps(meta).encode()
        while True:
            left = max(0.1, deadline - time.monotonic())
            for reply in self.session.get(self._keys[kind], payload=payload, attachment=att, timeout=left):
                if reply.ok is not None:
                    sample = reply.ok
                    return sample.payload.to_bytes(), (None if sample.attachment is None
                                                        else sample.attachment.to_bytes())
                raise PolicyServerError(f"policy server {self.name!r} at {self.endpoint}: "
                                        f"{reply.err.payload.to_bytes().decode(errors='replace')}")
            if kind != "info":
                raise PolicyServerError(f"policy server {self.name!r} at {self.endpoint} did not answer {kind} "
                                        f"(gone, or slower than {self.timeout_s:g} s)")
            if time.monotonic() >= deadline:
                raise PolicyServerError(f"no policy server {self.name!r} answers at {self.endpoint} "
                                        f"(key {self._keys[kind]}) within {self.timeout_s:g} s")
            time.sleep(0.05)

    def reset(self) -> None:
        self._query("reset", None, {"client": self.client, "seed": int(self.seed)})

    def act(self, observation: Mapping[str, np.ndarray], instruction: str) -> ActionChunk:
        arrays = {k: np.ascontiguousarray(v) for k, v in observation.items()}
        body, att = self._query("act", save_arrays(arrays), {"client": self.client, "instruction": instruction})
        meta = json.loads(att.decode()) if att else {}
        arr = load_arrays(body)
        return ActionChunk(left=arr["left"], right=arr["right"], route=tuple(meta["route"]),
                           route_source=meta["route_source"], progress=float(meta["progress"]), space=meta["space"])

    def close(self) -> None:
        if self._own:
            self.session.close()
            self._own = False


def serve_forever(server: PolicyServer, ready: Callable[[str], None] | None = None,
                  stop: threading.Event | None = None) -> None:
    """Block until ``stop`` is set (or SIGINT): the ``taoda serve`` loop."""
    stop = stop or threading.Event()
    if ready is not None:
        ready(f"serving policy {server.name!r}: exec_steps {server.info.exec_steps}, space {server.info.space}")
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
