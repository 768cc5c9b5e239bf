"""TAO-DA restaurant service scheduler: SimPy service model, dispatch, Zenoh bus.

Knows task *names* and robot *capabilities* only (from :class:`ServiceConfig`); never
reads simulator state. See ``scheduler/protocol.py`` for key expressions and payloads.
"""

from scheduler.bus import (
    BusConfig,
    FaultInjector,
    FaultSpec,
    LocalBus,
    LocalRobotLink,
    RobotClient,
    ZenohSchedulerBus,
    free_tcp_port,
    open_session,
)
from scheduler.config import (
    ArrivalSpec,
    FaultRules,
    HandoffRules,
    NodeSpec,
    OrderTemplate,
    RobotSpec,
    ServiceConfig,
    default_service_config,
    default_service_dict,
)
from scheduler.core import PartyInfo, ServiceScheduler, TaskInfo
from scheduler.dispatch import DISPATCHERS, Choice, Dispatcher, RobotView, TaskRequest, load_dispatcher
from scheduler.errors import BusError, SchedulerConfigError, SchedulerError, UnknownNameError
from scheduler.events import Event, EventKind, Outcome, TaskOutcome
from scheduler.lockstep import build_standins, run_lockstep, standin_durations
from scheduler.protocol import Keys
from scheduler.robots import StandInFault, TimedRobot

__all__ = [
    "DISPATCHERS", "ArrivalSpec", "BusConfig", "BusError", "Choice", "Dispatcher", "Event", "EventKind",
    "FaultInjector", "FaultRules", "FaultSpec", "HandoffRules", "Keys", "LocalBus", "LocalRobotLink", "NodeSpec",
    "OrderTemplate", "Outcome", "RobotClient", "RobotSpec", "RobotView", "SchedulerConfigError", "SchedulerError",
    "PartyInfo", "ServiceConfig", "ServiceScheduler", "StandInFault", "TaskInfo", "TaskOutcome", "TaskRequest", "TimedRobot",
    "UnknownNameError", "ZenohSchedulerBus", "build_standins", "default_service_config", "default_service_dict",
    "free_tcp_port", "load_dispatcher", "open_session", "run_lockstep", "standin_durations",
]
