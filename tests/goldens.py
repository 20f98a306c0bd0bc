"""Numeric goldens: y, A, B, z and H_u of each task at fixed, seeded points.

Shared by the golden test and by ``tests/golden/update.py`` (``make golden``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

GOLDEN_DIR = Path(__file__).resolve().parent / "golden"
SEED = 20261214
N_POINTS = 3


def sample_points(task, seed: int = SEED, n: int = N_POINTS) -> list[dict[str, list[float]]]:
    """Configurations near the nominal one: q within ~0.05 rad, chi_u within its prior."""
    rng = np.random.default_rng(seed)
    sigma0 = np.concatenate([g["sigma0"] for g in task.manifest["uncertainty"]]) \
        if task.manifest["uncertainty"] else np.zeros(0)
    out = []
    for _ in range(n):
        q = task.q_nominal + 0.05 * rng.standard_normal(task.dims["n_q"])
        u = task.chi_u0 + 0.1 * np.minimum(sigma0, 1.0) * rng.standard_normal(task.dims["n_u"])
        out.append({"q": q.tolist(), "chi_u": u.tolist()})
    return out


def evaluate_points(task, points) -> list[dict[str, list]]:
    rows = []
    for pt in points:
        task.reset()  # every point solved from the nominal chi_f: order-independent
        q, u = np.array(pt["q"]), np.array(pt["chi_u"])
        A, B = task.jacobians(q, u)
        rows.append({"q": pt["q"], "chi_u": pt["chi_u"], "chi_f": task.chi_f.tolist(),
                     "y": task.outputs(q, u).tolist(), "A": A.tolist(), "B": B.tolist(),
                     "z": task.measurements(q, u).tolist(),
                     "H_u": task.measurement_jacobian(q, u).tolist()})
    return rows


def golden_file(name: str) -> Path:
    return GOLDEN_DIR / f"{name}.json"


def write_golden(task) -> Path:
    path = golden_file(task.name)
    data = {"task": task.name, "seed": SEED, "points": evaluate_points(task, sample_points(task))}
    path.write_text(json.dumps(data, indent=1) + "\n")
    return path
