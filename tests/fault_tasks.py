"""Stand-ins for the experiment runner's task functions, for the interrupt and fault tests.

Module-level (picklable) so that spawned pool workers can import them: the tests put this
directory on ``sys.path`` of the script they start. Each writes its process id into
``$APPLENBV_FAULT_DIR`` before it sleeps or fails, so the test knows which workers to check.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any


def _mark(kind: str) -> None:
    folder = os.environ.get("APPLENBV_FAULT_DIR")
    if folder:
        Path(folder, f"{kind}-{os.getpid()}").write_text(str(os.getpid()), encoding="utf-8")


def slow_task(task: Any) -> dict[str, Any]:
    """A sweep task (the first ones are the controls) that never finishes on its own (an
    interrupt has to end it)."""
    _mark("task")
    time.sleep(600.0)
    raise AssertionError("slow_task was not interrupted")
