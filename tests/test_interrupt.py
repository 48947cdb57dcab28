"""Issue 15, "Hang": an interrupted ``applenbv experiment`` exits, and leaves no process behind.

The sweep runs in a child process (its own session, as a shell runs a foreground job) with the
task function replaced by one that sleeps (:func:`fault_tasks.slow_task`), so the interrupt
arrives while the first tasks (the controls) run, with every pool worker busy. SIGINT goes to
the whole process group, as Ctrl-C in a terminal does. The timeouts below only detect a hang
(the bug hung forever); they are not speed assertions.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent

SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
import fault_tasks
import applenbv.experiment.sweep as sweep
sweep.execute_task = fault_tasks.slow_task
from applenbv.cli import main
sys.argv = ["applenbv", "experiment", "--scenes", "generated:0-3", "--planners", "random",
            "--views", "1", "--out", {out!r}, "--cache-dir", {cache!r}, "--workers", "2",
            "--no-report"]
raise SystemExit(main())
"""

#: Seconds after which the test calls it a hang (the fixed sweep exits well within a second of
#: the signal; the bug never exited).
HANG_S = 60.0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (exited, not yet reaped by init) is not running.
    try:
        stat = Path(f"/proc/{pid}/stat").read_text(encoding="utf-8")
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _session_pids(sid: int) -> list[int]:
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text(encoding="utf-8").rsplit(")", 1)[1].split()
        except OSError:
            continue
        # fields: state ppid pgrp session ...
        if int(fields[3]) == sid and fields[0] != "Z":
            pids.append(int(entry.name))
    return pids


def _start(tmp_path: Path) -> tuple[subprocess.Popen[str], list[int]]:
    marks = tmp_path / "marks"
    marks.mkdir()
    script = SCRIPT.format(
        tests=str(HERE), out=str(tmp_path / "out"), cache=str(tmp_path / "cache")
    )
    child = subprocess.Popen(
        [sys.executable, "-c", script],
        env={**os.environ, "APPLENBV_FAULT_DIR": str(marks)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + HANG_S
    while len(list(marks.iterdir())) < 2:  # both workers inside a control task
        if child.poll() is not None or time.monotonic() > deadline:
            child.kill()
            _, err = child.communicate()
            pytest.fail(f"the sweep did not start its controls: {err}")
        time.sleep(0.05)
    workers = [int(p.read_text(encoding="utf-8")) for p in marks.iterdir()]
    return child, workers


def _finish(child: subprocess.Popen[str]) -> tuple[int, str]:
    try:
        _, err = child.communicate(timeout=HANG_S)
    except subprocess.TimeoutExpired:
        os.killpg(child.pid, signal.SIGKILL)
        child.communicate()
        pytest.fail("applenbv experiment hung after SIGINT")
    return child.returncode, err


def _lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if not line.startswith("pybullet build time")]


@pytest.mark.parametrize("second_sigint", [False, True], ids=["one-sigint", "two-sigints"])
def test_sigint_in_control_phase_exits_130_and_leaves_no_process(
    tmp_path: Path, second_sigint: bool
) -> None:
    child, workers = _start(tmp_path)
    os.killpg(child.pid, signal.SIGINT)
    if second_sigint:
        time.sleep(0.05)  # during the clean-up
        os.killpg(child.pid, signal.SIGINT)
    status, err = _finish(child)
    assert status == 130, err
    assert _lines(err) == ["applenbv experiment: interrupted"], err
    # The workers are gone, and so is every other process of the session (the resource
    # tracker exits once the last process holding its pipe has gone; give it a moment).
    deadline = time.monotonic() + HANG_S
    while _session_pids(child.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [pid for pid in workers if _alive(pid)]
    assert _session_pids(child.pid) == []


def test_sigint_to_main_process_only_terminates_the_busy_workers(tmp_path: Path) -> None:
    """``kill -INT <main pid>`` (or ``timeout -s INT``): the workers never see the signal."""
    child, workers = _start(tmp_path)
    child.send_signal(signal.SIGINT)
    status, err = _finish(child)
    assert status == 130, err
    assert _lines(err) == ["applenbv experiment: interrupted"], err
    assert not [pid for pid in workers if _alive(pid)]
