"""Re-generate the committed goldens: `generated/<task>/` sources and the numeric goldens in
`tests/golden/<task>.json`. Run by `make golden`, which then shows the diff."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE.parent))

from goldens import write_golden  # noqa: E402

import itascc  # noqa: E402

TASKS = ("contour_following", "laser_tracing")

if __name__ == "__main__":
    for name in TASKS:
        res = itascc.compile(ROOT / "task_specs" / f"{name}.yaml", ROOT / "generated")
        print(f"generated/{name}/ ({', '.join(sorted(res.emitted.files))})")
        print(f"  {write_golden(itascc.load(res.path)).relative_to(ROOT)}")
