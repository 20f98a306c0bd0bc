"""The report of a sweep (``DIR/report.md`` and PNGs), from ``DIR/results.csv``:

- the pass rate of each criterion (and of all together) with its 95 % Wilson interval; a
  failed sample (an error) fails every criterion;
- the distribution of each metric (histograms, the criterion's bound drawn);
- each metric against the parameters that matter most: Spearman's rank correlation of every
  parameter with every metric, the strongest ones drawn as scatter plots (failing samples
  marked);
- what the failing plants have in common: each parameter's rank correlation with failing,
  and its median among failing and passing samples;
- the worst samples, with the command that replays each.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from itascc.sweep.spec import METRICS, Criterion, Sweep

Z95 = 1.959963984540054


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k / n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, c - h), min(1.0, c + h))


def read_table(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as fh:
        r = csv.DictReader(fh)
        return list(r.fieldnames or []), list(r)


def _num(v: str) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 4 or np.ptp(x[ok]) == 0 or np.ptp(y[ok]) == 0:
        return float("nan")
    from scipy.stats import spearmanr

    return float(spearmanr(x[ok], y[ok]).statistic)


def write_report(out: Path, sweep: Sweep, spec_path: Path) -> list[Path]:
    out = Path(out)
    table = out / "results.csv"
    if not table.exists():
        return []
    cols, rows = read_table(table)
    n = len(rows)
    ok = np.array([r["status"] == "ok" for r in rows])
    params = [c for c in cols if c not in ("id", "status", "error", "seed")
              and c not in METRICS and not c.startswith("pass.")]
    params = [p for p in params if np.ptp(np.nan_to_num(
        np.array([_num(r[p]) for r in rows]), nan=0.0)) > 0]  # the varied ones
    metrics = [m for m in METRICS if m in cols and any(r[m] != "" for r in rows)]
    P = {p: np.array([_num(r[p]) for r in rows]) for p in params}
    M = {m: np.array([_num(r[m]) for r in rows]) for m in metrics}
    crit = {c.metric: c for c in sweep.criteria}
    passed = {c.metric: np.array([r.get(f"pass.{c.metric}") == "1" for r in rows])
              for c in sweep.criteria}
    all_pass = np.array([r.get("pass.all") == "1" for r in rows])
    files = [out / "report.md"]
    md = [f"# Sweep `{sweep.name}` of `{spec_path}`", ""]
    if sweep.description:
        md += [sweep.description, ""]
    md += [f"{n} of {sweep.samples} samples in the table, base scenario `{sweep.base}`"
           + (f" cut to {sweep.duration:g} s" if sweep.duration else "")
           + f", seed {sweep.seed}; {int((~ok).sum())} failed to run (counted as failing "
           "every criterion).", "", "## Pass rates (95 % Wilson interval)", "",
           "| criterion | bound | passed | rate | 95 % interval |",
           "| --- | --- | --- | --- | --- |"]
    for c in sweep.criteria:
        k = int(passed[c.metric].sum())
        lo, hi = wilson(k, n)
        md.append(f"| `{c.metric}` | {c.describe()} | {k}/{n} | {k / max(n, 1):.1%} | "
                  f"{lo:.1%} - {hi:.1%} |")
    k = int(all_pass.sum())
    lo, hi = wilson(k, n)
    md += [f"| **all** | | {k}/{n} | {k / max(n, 1):.1%} | {lo:.1%} - {hi:.1%} |", ""]
    errors = [r for r in rows if r["status"] != "ok"]
    if errors:
        md += ["Samples that failed to run:", ""]
        md += [f"- `{r['id']}`: {r['error']}" for r in errors[:20]]
        md.append("")
    # the metrics
    md += ["## Metrics", "", "| metric | median | 5 % | 95 % | min | max |",
           "| --- | --- | --- | --- | --- | --- |"]
    for m in metrics:
        v = M[m][np.isfinite(M[m])]
        if len(v):
            q = np.percentile(v, [50, 5, 95])
            md.append(f"| `{m}` | {q[0]:.4g} | {q[1]:.4g} | {q[2]:.4g} | {v.min():.4g} | "
                      f"{v.max():.4g} |")
    md.append("")
    files.append(_histograms(out, metrics, M, crit))
    md += ["![distributions](metrics.png)", ""]
    # metric against parameter
    rho = {(m, p): _spearman(P[p], M[m]) for m in metrics for p in params}
    md += ["## The parameters that matter (Spearman's rank correlation)", "",
           "| metric | strongest parameters (rho) |", "| --- | --- |"]
    tops: dict[str, list[str]] = {}
    for m in metrics:
        ranked = sorted((p for p in params if np.isfinite(rho[(m, p)])),
                        key=lambda p: -abs(rho[(m, p)]))[:3]
        tops[m] = ranked
        if ranked:
            md.append(f"| `{m}` | " + ", ".join(f"`{p}` ({rho[(m, p)]:+.2f})" for p in ranked)
                      + " |")
    md.append("")
    shown = [m for m in (list(crit) or metrics[:4]) if m in M and tops.get(m)]
    if shown:
        files.append(_scatter(out, shown, tops, P, M, all_pass, crit))
        md += ["![metric against parameters](parameters.png)", ""]
    # what the failing plants share
    fail = ~all_pass
    if fail.any() and all_pass.any() and params:
        md += ["## What the failing plants have in common", "",
               f"{int(fail.sum())} samples fail at least one criterion. Each parameter's rank "
               "correlation with failing (positive: larger values fail more), and its median "
               "among the failing and the passing samples:", "",
               "| parameter | rho with failing | median, failing | median, passing |",
               "| --- | --- | --- | --- |"]
        f = fail.astype(float)
        ranked = sorted(params, key=lambda p: -abs(np.nan_to_num(_spearman(P[p], f))))
        for p in ranked[:8]:
            r = _spearman(P[p], f)
            md.append(f"| `{p}` | {r:+.2f} | {np.nanmedian(P[p][fail]):.4g} | "
                      f"{np.nanmedian(P[p][~fail]):.4g} |")
        md += ["", "Per criterion, the parameters most tied to failing it:", "",
               "| criterion | failed | parameters (rho with failing it) |",
               "| --- | --- | --- |"]
        for c in sweep.criteria:
            fc = ~passed[c.metric]
            if not fc.any() or fc.all():
                continue
            ff = fc.astype(float)
            top = sorted(params, key=lambda p: -abs(np.nan_to_num(_spearman(P[p], ff))))[:3]
            md.append(f"| `{c.metric}` | {int(fc.sum())} | " + ", ".join(
                f"`{p}` ({_spearman(P[p], ff):+.2f})" for p in top) + " |")
        md.append("")
    # the worst samples
    md += ["## The worst samples", "", "Ranked by the criteria failed, then by how far past "
           "its bound the worst metric is (in units of the bound). Each replays alone, bit "
           "for bit, with its outputs (log, figures) in `DIR/ID/replay`:", "",
           "| sample | criteria failed | what | command |", "| --- | --- | --- | --- |"]
    worst = []
    for i, r in enumerate(rows):
        if r["status"] != "ok":
            worst.append((len(crit) + 1, np.inf, i, r["error"][:60]))
            continue
        fails = [c for c in sweep.criteria if not passed[c.metric][i]]
        top = max((c.margin(_num(r[c.metric])) for c in sweep.criteria), default=0.0)
        worst.append((len(fails), top, i, ", ".join(f"`{c.metric}` = {_num(r[c.metric]):.4g}"
                                                    for c in fails) or "(passes)"))
    worst.sort(key=lambda w: (-w[0], -w[1]))
    if any(w[0] for w in worst):  # the failing ones only
        worst = [w for w in worst if w[0]]
    for nf, _, i, what in worst[:10]:
        sid = rows[i]["id"]
        md.append(f"| `{sid}` | {nf} | {what} | `itascc simulate {spec_path} --sample "
                  f"{out / sid}` |")
    md.append("")
    (out / "report.md").write_text("\n".join(md))
    return files


def _histograms(out: Path, metrics: list[str], M: dict[str, np.ndarray],
                crit: dict[str, Criterion]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = max(len(metrics), 1)
    ncol = 4
    nrow = int(math.ceil(k / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4 * ncol, 2.6 * nrow), squeeze=False)
    for ax, m in zip(axes.ravel(), metrics):
        v = M[m][np.isfinite(M[m])]
        ax.hist(v, bins=min(30, max(5, len(v) // 4)), color="#4878a8")
        c = crit.get(m)
        for b in ([] if c is None else [c.max, c.min]):
            if b is not None:
                ax.axvline(b, color="#c03030", lw=1.5)
        ax.set_title(m, fontsize=9)
    for ax in axes.ravel()[len(metrics):]:
        ax.axis("off")
    fig.tight_layout()
    path = out / "metrics.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def _scatter(out: Path, shown: list[str], tops: dict[str, list[str]],
             P: dict[str, np.ndarray], M: dict[str, np.ndarray], all_pass: np.ndarray,
             crit: dict[str, Criterion]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(shown), 2, figsize=(9, 2.6 * len(shown)), squeeze=False)
    for row, m in zip(axes, shown):
        for ax, p in zip(row, tops[m][:2] + [None] * (2 - len(tops[m][:2]))):
            if p is None:
                ax.axis("off")
                continue
            ax.scatter(P[p][all_pass], M[m][all_pass], s=10, c="#4878a8", label="passes all")
            ax.scatter(P[p][~all_pass], M[m][~all_pass], s=14, c="#c03030", marker="x",
                       label="fails one or more")
            c = crit.get(m)
            for b in ([] if c is None else [c.max, c.min]):
                if b is not None:
                    ax.axhline(b, color="#c03030", lw=1, ls="--")
            ax.set_xlabel(p, fontsize=8)
            ax.set_ylabel(m, fontsize=8)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    path = out / "parameters.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def summary_rates(out: Path, sweep: Sweep) -> dict[str, Any]:
    """{criterion: (passed, n, lo, hi)} of DIR's table (for tests and the README)."""
    _, rows = read_table(Path(out) / "results.csv")
    n = len(rows)
    res = {}
    for name in [c.metric for c in sweep.criteria] + ["all"]:
        k = sum(r.get(f"pass.{name}") == "1" for r in rows)
        res[name] = (k, n, *wilson(k, n))
    return res
