"""Fixtures of the scheduler tests: real Zenoh sessions, always closed."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import pytest
from scheduler_testkit import DT, DURATIONS

from scheduler import (
    BusConfig,
    FaultInjector,
    FaultSpec,
    RobotClient,
    ServiceConfig,
    ServiceScheduler,
    StandInFault,
    TimedRobot,
    ZenohSchedulerBus,
    build_standins,
    free_tcp_port,
    run_lockstep,
)


@pytest.fixture
def zenoh_port() -> int:
    return free_tcp_port()


@dataclass
class ZenohTrial:
    """A scheduler on a listening Zenoh session plus in-process robots on their own
    sessions connected to it over loopback TCP (like separate programs)."""

    cfg: ServiceConfig
    bus: ZenohSchedulerBus
    clients: dict[str, RobotClient]
    scheduler: ServiceScheduler
    robots: list[TimedRobot]
    next_tick: int = 0
    closed: list[Any] = field(default_factory=list)

    def run(self, max_ticks: int = 3000, **kw: Any) -> int:
        self.next_tick = run_lockstep(self.scheduler, self.bus, self.robots, dt=DT, max_ticks=max_ticks,
                                      start_tick=self.next_tick, **kw)
        return self.next_tick

    def close(self) -> None:
        for c in self.clients.values():
            c.close()
        self.bus.close()


@pytest.fixture
def zenoh_trial(zenoh_port: int) -> Iterator[Any]:
    """Factory: ``zenoh_trial(service_dict, seed, ...)``; every trial is closed after."""
    made: list[ZenohTrial] = []

    def make(service: dict[str, Any], seed: int = 0, *, dispatcher: str = "nearest_idle",
             faults: FaultSpec | None = None, robot_faults: dict[str, StandInFault] | None = None,
             remote: tuple[str, ...] = (), run: str = "t", barrier_timeout_s: float = 0.5) -> ZenohTrial:
        cfg = ServiceConfig.from_dict(service)
        port = zenoh_port if not made else free_tcp_port()
        ep = f"tcp/127.0.0.1:{port}"
        inj = FaultInjector(faults, seed + 101) if faults else None
        bus = ZenohSchedulerBus(BusConfig(run=run, listen=(ep,), barrier_timeout_s=barrier_timeout_s), injector=inj)
        clients: dict[str, RobotClient] = {}
        trial = ZenohTrial(cfg, bus, clients, None, [])  # type: ignore[arg-type]
        made.append(trial)
        for i, r in enumerate(cfg.robots):
            if r.id in remote:
                continue
            rinj = FaultInjector(faults, seed + 1000 + i) if faults else None
            clients[r.id] = RobotClient(BusConfig(run=run, listen=(), connect=(ep,)), r.id, injector=rinj)
        for c in clients.values():
            c.wait_matched(timeout_s=10)
        bus.wait_for_robots(list(clients), timeout_s=10)
        trial.scheduler = ServiceScheduler(cfg, bus, dispatcher, seed=seed)
        trial.robots = build_standins(cfg, clients, seed, durations=DURATIONS, faults=robot_faults)
        return trial

    yield make
    for t in made:
        t.close()
