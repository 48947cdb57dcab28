"""What the diagnosis command lines share (:mod:`~applenbv.experiment.contacts`,
:mod:`~applenbv.experiment.ceiling`): one task per scene run in local processes, reported in the
order given whatever the order they finish in, and one JSON document with the command that made
it."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

from applenbv.experiment.executors import make_executor

__all__ = ["run_in_order", "write_document"]

T = TypeVar("T", bound=tuple[Any, ...])
R = TypeVar("R")


def run_in_order(
    function: Callable[[T], R],
    tasks: Sequence[T],
    *,
    workers: int,
    failed: str,
    progress: Callable[[T, R], str],
) -> list[R]:
    """Run ``function`` on every task (``tasks[i][0] == i``, task ``[1]`` its scene) in
    ``workers`` local processes (1: in this one) and return the results in the order given.

    Each finished task prints ``[done/total] `` and ``progress(task, result)`` to stderr; a
    task that raised ends the run with a :class:`RuntimeError` saying ``failed`` and the task's
    scene.
    """
    found: dict[int, R] = {}
    executor = make_executor(workers)
    try:
        for task, result in executor.map_unordered(function, tasks):
            if isinstance(result, BaseException):
                raise RuntimeError(f"{failed} {task[1]} failed: {result}") from result
            found[task[0]] = result
            print(
                f"[{len(found)}/{len(tasks)}] {progress(task, result)}", file=sys.stderr, flush=True
            )
    finally:
        executor.close()
    return [found[i] for i in range(len(tasks))]


def write_document(
    path: Path,
    *,
    module: str,
    argv: Sequence[str] | None,
    what: str,
    summary: dict[str, object],
    items: tuple[str, list[dict[str, Any]]],
) -> None:
    """Write ``{"what", "command", "summary", items[0]: items[1]}`` to ``path`` as indented
    JSON; the command is ``python -m <module>`` and ``argv`` (``sys.argv[1:]`` if ``None``)."""
    words = sys.argv[1:] if argv is None else argv
    document = {
        "what": what,
        "command": f"python -m {module} " + " ".join(words),
        "summary": summary,
        items[0]: items[1],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document, indent=1) + "\n", encoding="utf-8")
