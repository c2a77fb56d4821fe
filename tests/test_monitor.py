"""The monitor's view: the workers' table from their metrics, robust to odd or missing figures."""

import io

import pytest
from rich.console import Console

from common.wire import messages
from services import monitor

pytestmark = pytest.mark.timeout(60)


def worker_metrics(source: str, frames: int, **values: float) -> messages.Metrics:
    return messages.Metrics(source=source, version=3, frames=frames, time=0.0, values={"charts/fps": 1234.0, **values})


def text(view: monitor.View) -> str:
    out = io.StringIO()
    Console(file=out, width=200).print(view.render("r"))
    return out.getvalue()


def test_workers_table_shows_each_workers_cpu_split():
    view = monitor.View()
    cpu = {"cpu/collect_s": 6.0, "cpu/receive_s": 1.0, "cpu/send_s": 0.5, "cpu/loop_s": 8.0, "cpu/process_s": 10.0}
    view.worker(worker_metrics("w-a", 20_000, **cpu))
    view.worker(worker_metrics("w-b", 0))  # no CPU figures (yet)
    view.worker(worker_metrics("w-c", 10, **{**cpu, "cpu/process_s": 0.0}))  # nothing measured
    rows = {line.split()[1]: line for line in text(view).splitlines() if line.split()[1:2] and line.split()[1].startswith("w-")}
    # collect 6/10; transport = receive 1 + send 0.5 + zenoh threads (10 - 8) = 3.5 of 10
    assert "60%" in rows["w-a"] and "35%" in rows["w-a"] and "0.500" in rows["w-a"] and "1,234" in rows["w-a"]
    assert rows["w-b"].count("-") >= 3 and rows["w-c"].count("-") >= 3


def test_the_view_keeps_a_bounded_number_of_workers(monkeypatch):
    monkeypatch.setattr(monitor, "MAX_WORKERS_SHOWN", 3)
    view = monitor.View()
    for i in range(5):
        view.worker(worker_metrics(f"w-{i}", i))
    view.worker(worker_metrics("w-0", 99))  # a known worker is still updated
    assert sorted(view.workers) == ["w-0", "w-1", "w-2"] and view.workers["w-0"].frames == 99
