"""`tscl up`'s restart rule (services.up.Supervisor), driven without processes or a clock."""

from __future__ import annotations

from services.up import Child, Supervisor
from tests.conftest import FakeClock


def _child(name: str) -> Child:
    return Child(name, target=print, make_cfg=lambda restart: None)


def test_a_crashed_child_restarts_after_a_doubling_delay_up_to_the_limit():
    clock = FakeClock()
    supervisor, child = Supervisor(max_restarts=3, clock=clock), _child("w0")
    assert supervisor.check(child, None) == "running"
    delays = []
    for _ in range(3):
        assert supervisor.check(child, 1) == "scheduled"
        delays.append(child.next_start - clock.t)
        assert supervisor.check(child, 1) == "waiting"
        clock.t = child.next_start - 1e-6
        assert supervisor.check(child, 1) == "waiting"
        clock.t = child.next_start
        assert supervisor.check(child, 1) == "restart" and child.next_start == 0.0
        assert supervisor.check(child, None) == "running"
    assert delays == [1.0, 2.0, 4.0] and child.restarts == 3
    assert supervisor.check(child, -9) == "give up"  # a SIGKILL counts like any crash


def test_the_delay_stops_growing_at_30_s():
    clock = FakeClock()
    supervisor, child = Supervisor(max_restarts=100, clock=clock), _child("teacher")
    child.restarts = 7
    assert supervisor.check(child, 1) == "scheduled" and child.next_start - clock.t == 30.0


def test_the_learner_and_the_evaluator_end_by_themselves_and_a_worker_does_not():
    supervisor = Supervisor(max_restarts=0, clock=FakeClock())
    assert supervisor.check(_child("learner"), 0) == "ended"
    assert supervisor.check(_child("evaluator"), 0) == "ended"
    assert supervisor.check(_child("w3"), 0) == "give up"  # a worker has no budget of its own in tscl up
    assert supervisor.check(_child("learner"), 1) == "give up"
