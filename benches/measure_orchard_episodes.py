"""Time nbv episodes on the first orchard scenes, stage by stage.

Run from the repository root (or with ``PYTHONPATH`` pointing at another checkout's
``python/`` to time that build):

    python benches/measure_orchard_episodes.py OUT.json [N_SCENES]

Runs ``nbv`` for 6 moves, seed 0, on ``suite:orchard/0`` .. ``suite:orchard/N-1`` (default 4)
and writes the wall time of each episode, its moves and requests, and its stage times summed
from the episode's view records (``ViewRecord.times``), with the totals per move. Used for the
before/after pairs of ``docs/results/episode_speed.json`` (run alternately with the other build
in one session: the 2-core machine is shared, so compare pairs, not runs).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time

import applenbv
from applenbv.world import resolve_scene


def main(out_path: str, n_scenes: int) -> None:
    episodes: list[dict[str, object]] = []
    moves: list[int] = []
    t0 = time.perf_counter()
    for s in range(n_scenes):
        start = time.perf_counter()
        result = applenbv.run_episode(
            resolve_scene(f"suite:orchard/{s}"), "nbv", seed=0, max_views=6
        )
        wall_ms = 1000.0 * (time.perf_counter() - start)
        stages: dict[str, float] = {}
        for view in result.views:
            for name, value in dataclasses.asdict(view.times).items():
                stages[name] = stages.get(name, 0.0) + float(value)
        moves.append(result.n_moves)
        episodes.append(
            {
                "scene": f"suite:orchard/{s}",
                "wall_ms": round(wall_ms, 1),
                "n_moves": result.n_moves,
                "n_requests": len(result.views) - 1,
                "stage_ms": {k: round(v, 1) for k, v in stages.items()},
            }
        )
    wall_ms = 1000.0 * (time.perf_counter() - t0)
    n_moves = sum(moves)
    out = {
        "episodes": episodes,
        "wall_ms": round(wall_ms, 1),
        "n_moves": n_moves,
        "wall_ms_per_move": round(wall_ms / max(n_moves, 1), 1),
    }
    with open(out_path, "w") as f:
        json.dump(out, f, indent=1)
    print(out_path, out["wall_ms_per_move"], "ms per move over", n_moves, "moves")


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3):
        sys.exit("usage: python benches/measure_orchard_episodes.py OUT.json [N_SCENES]")
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) == 3 else 4)
