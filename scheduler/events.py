"""Decision records: every scheduler decision is one frozen :class:`Event`.

The event list is the material for the trial report and the Rerun timeline, and the
object of the determinism contract: same config, seed and inputs => equal lists.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class EventKind(str, Enum):
    """What happened. The string value is what reports and recordings show."""

    PARTY_ARRIVED = "party_arrived"  # a party came in (reason: party size, order)
    PARTY_SEATED = "party_seated"  # a table was reserved for it (reason: table)
    PARTY_LEFT = "party_left"  # every node of its graph is terminal (reason: served|failed)
    ACTIVITY_STARTED = "activity_started"  # a party activity (order, eat) began
    ACTIVITY_ENDED = "activity_ended"
    TASK_CREATED = "task_created"
    PRE_DISPATCHED = "pre_dispatched"  # given to a robot before its deps are done (tau_pre)
    DISPATCHED = "dispatched"  # given to a robot, deps done
    QUEUED = "queued"  # given to a busy robot, goes out when the robot is free
    SENT = "sent"  # the assignment went out on the bus (reason: go|travel)
    STARTED = "started"  # deps done: the robot is told to go
    TAU_PRE_PASSED = "tau_pre_passed"  # published progress crossed tau_pre
    DONE = "done"  # completion claim accepted (progress >= tau_done)
    CLAIM_REJECTED = "claim_rejected"  # claim with progress < tau_done
    CLAIM_IGNORED = "claim_ignored"  # claim for an attempt that is no longer current
    ATTEMPT_FAILED = "attempt_failed"  # the robot reported its attempt failed (reason: attempt: why)
    TIMED_OUT = "timed_out"
    ROBOT_LOST = "robot_lost"  # liveliness lost, silent, or stalled
    REQUEUED = "requeued"  # task taken back from a robot after a fault, will be re-assigned
    FAILED = "failed"  # terminal failure, with reason


@dataclass(frozen=True)
class Event:
    """One decision. ``time`` is sim time [s]; empty strings mean 'not applicable'."""

    time: float  # sim time of the decision [s]
    kind: EventKind
    robot: str = ""  # robot id
    task: str = ""  # task id ("p3.cook") -- see Task.id
    party: int = -1  # party number, -1 if none
    reason: str = ""  # human-readable why, stable text (tests compare it)

    def as_dict(self) -> dict:
        return {"time": self.time, "kind": self.kind.value, "robot": self.robot,
                "task": self.task, "party": self.party, "reason": self.reason}


class Outcome(str, Enum):
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class TaskOutcome:
    """The one terminal result of a robot task."""

    task: str  # task id ("p3.cook")
    name: str  # task-library name ("cook_dumplings")
    party: int
    outcome: Outcome
    robot: str  # robot whose claim was accepted; "" if failed
    time: float  # sim time of the outcome [s]
    attempts: int  # attempts made (1 = first try succeeded)
    reason: str  # "" for done; why, for failed
