"""The cases the tick benchmarks time (``world_tick.py``, ``traffic_tick.py``), from their command line.

Each case is a density preset (its own car count) or a fixed car count with the medium preset's
drivers. Small arguments (``--ticks 20 --warmup 5 --presets light --cars``) make a smoke test that
runs in seconds.
"""

from __future__ import annotations

import argparse

PRESETS = ("light", "medium", "heavy")
CAR_COUNTS = (20, 100, 300, 1000)


def parse_cases(parser: argparse.ArgumentParser, ticks: int,
                warmup: int) -> tuple[argparse.Namespace, list[tuple[str, int | None]]]:
    """Add ``--ticks``, ``--warmup``, ``--presets`` and ``--cars`` to ``parser``, parse the command
    line, and return the arguments and the cases as (preset, car count or None for the preset's)."""
    parser.add_argument("--ticks", type=int, default=ticks, help=f"timed ticks per case (default {ticks})")
    parser.add_argument("--warmup", type=int, default=warmup,
                        help=f"untimed ticks before each case: JIT compile, traffic settles (default {warmup})")
    parser.add_argument("--presets", nargs="*", default=list(PRESETS), choices=PRESETS,
                        help="density presets to time (default all)")
    parser.add_argument("--cars", nargs="*", type=int, default=list(CAR_COUNTS),
                        help="fixed car counts to time with medium drivers (default 20 100 300 1000)")
    args = parser.parse_args()
    if args.ticks < 1 or args.warmup < 0 or any(n < 0 for n in args.cars):
        parser.error(f"--ticks must be >= 1, --warmup and --cars >= 0; got {args.ticks}, {args.warmup}, {args.cars}")
    return args, [(name, None) for name in args.presets] + [("medium", n) for n in args.cars]
