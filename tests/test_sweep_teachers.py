"""teachers.md: per curriculum run and subtask, the share of the teacher's decisions and the frames
of the first and last, from the decisions log or its gzipped copy."""

from __future__ import annotations

import gzip
import json

from common.runtime import run_folder
from lab.sweep import teachers


def _log(rows) -> str:
    return "".join(json.dumps({"kind": "decision", "subtask": s, "frames": f}) + "\n" for s, f in rows)


def test_shares_and_moves_per_subtask_from_the_log_or_its_copy_with_a_torn_line_skipped(tmp_path):
    manual, sampling, target = tmp_path / "trajB-M3S3-s0", tmp_path / "sampling-M3S3-s0", tmp_path / "a2c-M3S3-s0"
    for d in (manual, sampling, target):
        d.mkdir()
    (manual / run_folder.TEACHER_DECISIONS).write_text(
        _log([("M1S1", 0), ("M1S1", 400), ("M2S1", 1000), ("M2S1", 1900), ("M3S3", 2000)]) + '{"subtask": "M3')
    (sampling / f"{run_folder.TEACHER_DECISIONS}.gz").write_bytes(gzip.compress(_log([("M3S3", 0), ("M1S1", 10), ("M3S3", 20)]).encode()))
    teachers.write(tmp_path, [manual, sampling, target])
    lines = (tmp_path / "teachers.md").read_text().splitlines()
    assert "| trajB-M3S3-s0 | M1S1 | 2 | 40.0% | 0 | 400 |" in lines
    assert "| trajB-M3S3-s0 | M2S1 | 2 | 40.0% | 1,000 | 1,900 |" in lines
    assert "| trajB-M3S3-s0 | M3S3 | 1 | 20.0% | 2,000 | 2,000 |" in lines
    assert "| sampling-M3S3-s0 | M3S3 | 2 | 66.7% | 0 | 20 |" in lines
    assert "| sampling-M3S3-s0 | M1S1 | 1 | 33.3% | 10 | 10 |" in lines
    assert not any("a2c-M3S3-s0" in line for line in lines)  # no curriculum, no decisions


def test_no_curriculum_run_writes_no_file(tmp_path):
    (tmp_path / "a2c-M3S3-s0").mkdir()
    teachers.write(tmp_path, [tmp_path / "a2c-M3S3-s0", tmp_path / "not-started"])
    assert not (tmp_path / "teachers.md").exists()
