"""Read a trial recording back with the Rerun SDK and summarise it (``restaurant inspect``).

Uses ``rerun.chunk.RrdReader`` (Rerun 0.41 has no ``rr.dataframe``): every chunk of the
first recording store is streamed once; entities, the ``sim_time`` range and the text-log
events per robot are collected from the chunks' Arrow record batches.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

from restaurant.errors import RestaurantError
from restaurant.recorder import TIMELINE


class InspectError(RestaurantError):
    """A recording that cannot be read; the message says why in one line."""


@dataclass(frozen=True)
class EntityInfo:
    path: str  # entity path ("/robots/g1_0/events")
    rows: int  # rows logged over all chunks
    static: bool  # logged as static data (no timeline)
    components: tuple[str, ...]  # component columns, e.g. ("TextLog:level", "TextLog:text")


@dataclass(frozen=True)
class RecordingSummary:
    application_id: str
    recording_id: str
    entities: tuple[EntityInfo, ...]  # sorted by path
    time_range_s: tuple[float, float] | None  # min and max sim_time [s]; None if nothing is temporal
    events: dict[str, tuple[tuple[float, str], ...]]  # robot id (or "scheduler") -> (sim time [s], text), sorted
    timelines: tuple[str, ...]  # every timeline seen (a clean recording has only sim_time)
    views: tuple[tuple[str, str], ...] = ()  # the blueprint's views: (kind, name), sorted; () = no blueprint


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())


def summarize(path: str | Path) -> RecordingSummary:
    """Read ``path`` and summarise it; a missing or corrupt file raises :class:`InspectError`."""
    from rerun.chunk import RrdReader

    p = Path(path)
    if not p.is_file():
        raise InspectError(f"no recording at {str(p)!r}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no footer" warning: the error below says it better
            reader = RrdReader(p)
            stores = reader.recordings()
            if not stores:
                raise InspectError(f"{str(p)!r} holds no recording")
            store = stores[0]
            rows: dict[str, int] = {}
            static: dict[str, bool] = {}
            comps: dict[str, set[str]] = {}
            timelines: set[str] = set()
            lo, hi = None, None
            events: dict[str, list[tuple[float, str]]] = {}
            for chunk in reader.stream(store=store):
                ent = chunk.entity_path
                if ent.startswith("/__"):
                    continue  # SDK bookkeeping (properties)
                rows[ent] = rows.get(ent, 0) + chunk.num_rows
                static[ent] = static.get(ent, True) and chunk.is_static
                timelines.update(chunk.timeline_names)
                rb = chunk.to_record_batch()
                names = rb.schema.names
                comps.setdefault(ent, set()).update(n for n in names if ":" in n and not n.startswith("rerun."))
                if TIMELINE not in names:
                    continue
                ns = rb.column(TIMELINE).cast("int64").to_pylist()
                ts = [v / 1e9 for v in ns if v is not None]
                if ts:
                    lo = min(ts) if lo is None else min(lo, min(ts))
                    hi = max(ts) if hi is None else max(hi, max(ts))
                if ent.endswith("/events") and "TextLog:text" in names:
                    who = ent.split("/")[2] if ent.startswith("/robots/") else ent.strip("/").split("/")[0]
                    texts = rb.column("TextLog:text").to_pylist()
                    for t, txt in zip(ns, texts):
                        for line in txt or ():
                            events.setdefault(who, []).append((t / 1e9, line))
            views = _blueprint_views(reader)
    except InspectError:
        raise
    except (RuntimeError, ValueError, OSError) as err:
        raise InspectError(f"cannot read {str(p)!r}: {_one_line(err)}") from None
    ents = tuple(EntityInfo(e, rows[e], static[e], tuple(sorted(comps[e]))) for e in sorted(rows))
    return RecordingSummary(
        application_id=store.application_id, recording_id=store.recording_id, entities=ents,
        time_range_s=None if lo is None else (lo, hi),
        events={k: tuple(sorted(v)) for k, v in sorted(events.items())}, timelines=tuple(sorted(timelines)),
        views=views,
    )


def _blueprint_views(reader) -> tuple[tuple[str, str], ...]:
    """(view kind, display name) of every view in the file's blueprint store, sorted."""
    out = []
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            rb = chunk.to_record_batch()
            if "ViewBlueprint:display_name" not in rb.schema.names:
                continue
            kinds = rb.column("ViewBlueprint:class_identifier").to_pylist()
            names = rb.column("ViewBlueprint:display_name").to_pylist()
            for k, n in zip(kinds, names):
                out.append((_first(k), _first(n)))
    return tuple(sorted(out))


def _first(v) -> str:
    while isinstance(v, list):
        v = v[0] if v else ""
    return str(v)


def format_summary(s: RecordingSummary, max_events: int = 5) -> str:
    """Plain-text report of a summary (what ``restaurant inspect`` prints)."""
    out = [f"recording {s.recording_id} (application {s.application_id})"]
    if s.time_range_s is None:
        out.append(f"{TIMELINE}: none")
    else:
        out.append(f"{TIMELINE}: {s.time_range_s[0]:.3f} s .. {s.time_range_s[1]:.3f} s")
    out.append(f"timelines: {', '.join(s.timelines) or 'none'}")
    out.append(f"blueprint: {len(s.views)} views" + (f" ({', '.join(n for _, n in s.views)})" if s.views else ""))
    out.append(f"entities ({len(s.entities)}):")
    for e in s.entities:
        out.append(f"  {e.path}  {e.rows} rows{' static' if e.static else ''}  [{', '.join(e.components)}]")
    out.append(f"events ({sum(len(v) for v in s.events.values())}):")
    for who, evs in s.events.items():
        out.append(f"  {who}: {len(evs)}")
        for t, text in evs[:max_events]:
            out.append(f"    {t:9.3f} s  {text}")
        if len(evs) > max_events:
            out.append(f"    ... {len(evs) - max_events} more")
    return "\n".join(out)
