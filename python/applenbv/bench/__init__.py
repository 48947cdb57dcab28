"""``applenbv bench``: the core timed side by side with the tools people would use instead.

Sections (:data:`~applenbv.bench.config.SECTIONS`): map integration against OctoMap, sphere
fitting against the seed's Open3D + pyransac3d pipeline and a numpy RANSAC, view selection,
scaling in points and apples, and the stage breakdown of real episodes. Every number is a median
over repeats with its spread (:mod:`~applenbv.bench.timing`) and every comparison a ratio
measured in the same run. Peers are optional (``pip install applenbv[bench]``); a missing one is
reported as skipped (:mod:`~applenbv.bench.peers`).
"""

from applenbv.bench.cli import add_bench_parser, run_bench_command
from applenbv.bench.config import SECTIONS, BenchConfig
from applenbv.bench.runner import run_bench
from applenbv.bench.timing import Timing, time_call

__all__ = [
    "SECTIONS",
    "BenchConfig",
    "Timing",
    "add_bench_parser",
    "run_bench",
    "run_bench_command",
    "time_call",
]
