"""The arms' one sequencing model (`agents.skills.MoveSequence`), on plain joint moves."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from agents.errors import ControlError
from agents.skills import MoveSequence, Trajectory, settle_times


@dataclass
class JointMove:
    goal: float | None  # None: unreachable
    rows: int
    label: str = ""
    until: object = None


def plan(move: JointMove, q0: np.ndarray, state) -> Trajectory:
    if move.goal is None:
        raise ControlError(f"{move.label}: not reachable")
    goal = np.full_like(q0, move.goal)
    q = q0 + (goal - q0) * (np.arange(1, move.rows + 1) / move.rows)[:, None]
    return Trajectory(q, goal, until=move.until)


def run(seq: MoveSequence, measured: np.ndarray, calls: int) -> list:
    out = []
    for _ in range(calls):
        row = seq.step(None, lambda: measured)
        out.append(None if row is None else (row[0].label, row[2], float(row[1].q[row[2], 0])))
    return out


def test_moves_run_in_order_each_from_the_last_goal():
    reads = []
    measured = np.zeros(2)

    def q_now():
        reads.append(1)
        return measured

    seq = MoveSequence([JointMove(1.0, 2, "a"), JointMove(3.0, 2, "b")], plan)
    assert seq.progress == 0.0 and seq.label == "a"
    rows = []
    while (row := seq.step(None, q_now)) is not None:
        rows.append((row[0].label, row[2], float(row[1].q[row[2], 0])))
        if len(rows) == 1:
            assert seq.progress == pytest.approx(0.25)
    assert rows == [("a", 0, 0.5), ("a", 1, 1.0), ("b", 0, 2.0), ("b", 1, 3.0)]
    assert len(reads) == 1  # the measured joints start the first move only; "b" starts from a's goal
    assert seq.done and seq.progress == 1.0 and seq.label == "done" and seq.step(None, q_now) is None


def test_until_ends_a_move_before_its_next_row():
    flag = {"now": False}
    seq = MoveSequence([JointMove(1.0, 10, "wait", until=lambda: flag["now"]), JointMove(2.0, 1, "next")], plan)
    assert run(seq, np.zeros(1), 2) == [("wait", 0, 0.1), ("wait", 1, 0.2)]
    flag["now"] = True
    assert run(seq, np.zeros(1), 2) == [("next", 0, 2.0), None]
    assert seq.done


def test_an_unreachable_move_stops_the_sequence_with_its_reason():
    seq = MoveSequence([JointMove(1.0, 1, "a"), JointMove(None, 1, "b"), JointMove(2.0, 1, "c")], plan)
    assert run(seq, np.zeros(1), 3) == [("a", 0, 1.0), None, None]
    assert seq.failed == "b: not reachable" and not seq.done


def test_settle_times_sum_one_period_at_a_time_and_give_at_least_one_row():
    t = settle_times(0.05, 0.2)
    assert t[-1] >= 0.2 and (len(t) == 1 or t[-2] < 0.2) and 4 <= len(t) <= 5
    assert settle_times(0.05, 0.0) == [0.05]
    with pytest.raises(ControlError, match="at least one row"):
        Trajectory(np.zeros((0, 3)), np.zeros(3))


def test_the_planner_gets_what_the_robot_reads_when_a_move_starts():
    seen = []

    def planning(move, q0, state):
        seen.append(state)
        return plan(move, q0, state)

    seq = MoveSequence([JointMove(1.0, 2, "a"), JointMove(2.0, 1, "b")], planning)
    for state in ("t0", "t1", "t2"):
        seq.step(state, lambda: np.zeros(1))
    assert seen == ["t0", "t2"]  # "a" planned at its first step, "b" at its own
