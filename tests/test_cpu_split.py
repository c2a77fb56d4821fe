"""A worker's CPU split: thread CPU per phase, waiting counted nowhere, shares that add up."""

import threading
import time

import pytest

from common.runtime.cpu_split import CPU_PHASES, CpuSplit, cpu_shares

pytestmark = pytest.mark.timeout(60)


def spin(seconds: float) -> None:
    end = time.thread_time() + seconds
    while time.thread_time() < end:
        pass


def test_phases_count_this_threads_cpu_and_not_its_waiting():
    cpu = CpuSplit()
    with cpu.phase("receive"):
        spin(0.05)  # before start: not counted
    cpu.start()
    with cpu.phase("collect"):
        spin(0.2)
    with cpu.phase("receive"):
        time.sleep(0.3)  # waiting costs no CPU
    other = threading.Thread(target=spin, args=(0.2,))  # another thread: the process's, not the loop's
    other.start()
    other.join()
    v = cpu.values()
    assert v["cpu/collect_s"] >= 0.2 and v["cpu/receive_s"] < 0.05 and v["cpu/send_s"] == 0
    assert v["cpu/loop_s"] >= v["cpu/collect_s"] and v["cpu/process_s"] - v["cpu/loop_s"] >= 0.15
    shares = cpu_shares(v)
    assert sum(shares[k] for k in (*CPU_PHASES, "zenoh_threads", "rest")) == pytest.approx(1.0)
    assert shares["transport"] == pytest.approx(shares["receive"] + shares["send"] + shares["zenoh_threads"])


def test_shares_need_measured_cpu():
    with pytest.raises(ValueError, match="no CPU time"):
        cpu_shares({"cpu/collect_s": 0.0, "cpu/receive_s": 0.0, "cpu/send_s": 0.0, "cpu/loop_s": 0.0, "cpu/process_s": 0.0})
