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
import queue
import threading
import time
from collections import Counter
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
MAX_BATCH = 256
"""The most requests one forward pass answers."""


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

    ``act`` queries go to one worker thread in the order Zenoh delivers them. With ``max_batch`` > 1
    the worker answers every request waiting (up to ``max_batch``, from distinct clients), after
    waiting up to ``batch_window_s`` for more once the first has come, in one forward pass when the
    clients' policies are TAO-DA instances of one model (:meth:`TaoDaPolicy.act_batch`); any other
    policy answers its requests one by one. ``max_batch`` 1 (the default) answers each request alone:
    the chunks then equal the in-process ones bit for bit. A batched chunk equals its lone one up to
    float rounding (a batched matrix product rounds differently: at most 3e-7 measured here), and
    which requests share a batch depends on when they arrive, so batched trials can differ from
    in-process ones; batching is for throughput (several trials, or a GPU host, on one server).
    """

    def __init__(self, factory: Callable[[], BasePolicy], *, name: str = DEFAULT_NAME,
                 listen: tuple[str, ...] = ("tcp/127.0.0.1:7450",), connect: tuple[str, ...] = (),
                 session: zenoh.Session | None = None, max_batch: int = 1, batch_window_s: float = 0.0) -> None:
        if not (isinstance(max_batch, int) and not isinstance(max_batch, bool) and 1 <= max_batch <= MAX_BATCH):
            raise PolicyServerError(f"max_batch must be an int in [1, {MAX_BATCH}], got {max_batch!r}")
        if not (isinstance(batch_window_s, (int, float)) and 0.0 <= batch_window_s <= 1.0):
            raise PolicyServerError(f"batch_window_s must be in [0, 1] s, got {batch_window_s!r}")
        self.factory = factory
        self.name = name
        self.max_batch, self.batch_window_s = max_batch, float(batch_window_s)
        self._keys = _keys(name)
        probe = factory()
        cfg = getattr(getattr(probe, "model", None), "cfg", None)
        self.info = ServerInfo(name, policy_exec_steps(probe), int(getattr(probe, "horizon", getattr(cfg, "horizon", 16))),
                               str(getattr(cfg, "action_space", getattr(probe, "space", "joint"))))
        self._clients: dict[str, BasePolicy] = {}
        self._lock = threading.Lock()  # the clients' policies: reset and act never run at once
        self._queue: queue.Queue = queue.Queue()
        self._own = session is None
        self.session = open_session(listen, connect) if session is None else session
        self.served = 0  # chunks answered
        self.batches: Counter[int] = Counter()  # forward passes by batch size (bounded: at most max_batch keys)
        self._worker = threading.Thread(target=self._work, name=f"policy-server-{name}", daemon=True)
        self._worker.start()
        cb = zenoh.handlers.Callback
        self._queryables = [
            self.session.declare_queryable(self._keys["info"], cb(self._on_info, indirect=False)),
            self.session.declare_queryable(self._keys["reset"], cb(self._on_reset, indirect=False)),
            self.session.declare_queryable(self._keys["act"], cb(self._on_act, indirect=False)),
        ]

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
        try:
            meta = _meta(query.attachment)
            obs = load_arrays(query.payload.to_bytes()) if query.payload is not None else {}
        except Exception as err:  # noqa: BLE001 - the client gets the message
            query.reply_err(_err(err))
            return
        self._queue.put((query, meta, obs))  # answered by the worker; the query stays open until then

    # the worker -----------------------------------------------------------------------------
    def _work(self) -> None:
        held: list = []  # requests of a client already in the batch being formed: they wait a round
        while True:
            first = held.pop(0) if held else self._queue.get()
            if first is None:
                return
            batch, seen = [first], {str(first[1].get("client", ""))}
            deadline = time.monotonic() + self.batch_window_s
            while len(batch) < self.max_batch:
                try:
                    item = self._queue.get(timeout=max(0.0, deadline - time.monotonic())) \
                        if self.batch_window_s > 0 else self._queue.get_nowait()
                except queue.Empty:
                    break
                if item is None:
                    self._queue.put(None)  # stop after this batch
                    break
                cid = str(item[1].get("client", ""))
                (held if cid in seen else batch).append(item)
                seen.add(cid)
            self._answer(batch)

    def _answer(self, batch: list) -> None:
        from taoda_policy.policy import TaoDaPolicy  # torch only where a batch is formed (clients stay light)

        replies: list = []
        with self._lock:
            policies, errors = [], {}
            for k, (_, meta, _) in enumerate(batch):
                try:
                    policies.append(self._client(meta))
                except Exception as err:  # noqa: BLE001
                    errors[k] = err
                    policies.append(None)
            ok = [k for k in range(len(batch)) if k not in errors]
            chunks: dict[int, ActionChunk] = {}
            groups: dict[int, list[int]] = {}
            for k in ok:  # TAO-DA instances of one model share a forward pass
                p = policies[k]
                key = id(p.model) if isinstance(p, TaoDaPolicy) else -1 - k
                groups.setdefault(key, []).append(k)
            for ks in groups.values():
                obs, instr = [batch[k][2] for k in ks], [str(batch[k][1].get("instruction", "")) for k in ks]
                try:
                    if isinstance(policies[ks[0]], TaoDaPolicy):
                        got = TaoDaPolicy.act_batch([policies[k] for k in ks], obs, instr)
                    else:
                        got = [policies[ks[0]].act(obs[0], instr[0])]
                    chunks.update(zip(ks, got))
                except Exception as err:  # noqa: BLE001 - each client of the pass gets the message
                    errors.update({k: err for k in ks})
                self.batches[len(ks)] += 1
            for k, (query, _, _) in enumerate(batch):
                if k in errors:
                    replies.append((query, None, errors[k]))
                    continue
                chunk = chunks[k]
                body = save_arrays({"left": np.ascontiguousarray(chunk.left, np.float32),
                                    "right": np.ascontiguousarray(chunk.right, np.float32)})
                att = json.dumps({"route": [int(chunk.route[0]), int(chunk.route[1])],
                                  "route_source": chunk.route_source, "progress": float(chunk.progress),
                                  "space": chunk.space}).encode()
                replies.append((query, (body, att), None))
                self.served += 1
        for query, ok_reply, err in replies:
            try:
                if err is not None:
                    query.reply_err(_err(err))
                else:
                    query.reply(self._keys["act"], ok_reply[0], attachment=ok_reply[1])
            finally:
                query.drop()  # the query's final reply: the client's get ends here

    def close(self) -> None:
        for q in self._queryables:
            q.undeclare()
        self._queryables = []
        if self._worker.is_alive():
            self._queue.put(None)
            self._worker.join(timeout=5.0)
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
