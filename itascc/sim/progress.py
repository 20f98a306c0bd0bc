"""The progress bar of a simulation, on stderr."""

from __future__ import annotations

import sys


def progress_bar(k: int, n: int, t: float, duration: float) -> None:
    """At cycle k of n (simulated time t of duration): redrawn 50 times a run, ended with a
    newline at the last cycle."""
    if k % max(n // 50, 1) == 0:
        bar = "#" * int(50 * k / n)
        sys.stderr.write(f"\r[{bar:<50}] {t:6.1f}/{duration:.0f} s")
        sys.stderr.flush()
    if k == n - 1:
        sys.stderr.write("\n")
