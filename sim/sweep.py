"""Paired parameter sweeps: a grid of pipeline parameters, every cell on the same trials.

Every cell runs trials 0..N-1 of one (preset, seed): the same launches and the same noise streams
(``sim.parallel``), so cells differ only by their parameters and two cells can be compared trial by
trial. Against the first cell (the reference), each cell reports the paired difference of the hit
and return rates and McNemar's exact test on the discordant trials: with b trials where only the cell
succeeds and c where only the reference does, under H0 (no difference) b ~ Binomial(b + c, 1/2), and
the two-sided p-value is min(1, 2 P(X <= min(b, c))).

Parameter names are the registry's (``cyboracket_console.params``: the console's sliders and
``PUT /api/params``); a registry parameter's config path (``swing.backswing_s``) names it too.
"""
from __future__ import annotations

import csv
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path

from sim.evaluation import wilson_interval


class SweepError(ValueError):
    """A sweep specification the registry refuses (unknown name, bad or out-of-range value, empty grid)."""


def mcnemar_exact_p(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value for b and c discordant pairs (exact binomial test, p = 1/2)."""
    if b < 0 or c < 0:
        raise SweepError(f"discordant counts must be >= 0, got {b}, {c}")
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    # P(X <= k) for X ~ Bin(n, 1/2), summed in log space (n may be in the thousands).
    log_terms = [math.lgamma(n + 1) - math.lgamma(i + 1) - math.lgamma(n - i + 1) - n * math.log(2.0) for i in range(k + 1)]
    top = max(log_terms)
    tail = math.exp(top) * sum(math.exp(t - top) for t in log_terms)
    return min(1.0, 2.0 * tail)


def parse_sets(specs: list[str], registry=None) -> list[tuple[str, list[float]]]:
    """``["NAME=v1,v2,...", ...]`` -> [(registry name, [validated values])]; SweepError on a bad entry."""
    from cyboracket_console.params import DEFAULT_REGISTRY, ParamError

    registry = registry or DEFAULT_REGISTRY
    by_path = {s.path: s.name for s in registry.specs}
    axes: list[tuple[str, list[float]]] = []
    for spec in specs:
        name, sep, values = spec.partition("=")
        name = name.strip()
        if not sep or not values.strip():
            raise SweepError(f"--set takes NAME=V1,V2,... (got {spec!r})")
        name = by_path.get(name, name)
        try:
            registry.spec(name)
            vals = [registry.validate(name, v.strip()) for v in values.split(",") if v.strip()]
        except ParamError as exc:
            raise SweepError(str(exc)) from None
        if len(set(vals)) != len(vals):
            raise SweepError(f"{name}: a value appears twice in {values!r}")
        if any(a == name for a, _ in axes):
            raise SweepError(f"{name} is set twice: give all its values in one --set")
        axes.append((name, vals))
    if not axes:
        raise SweepError("a sweep needs at least one --set NAME=V1,V2,...")
    return axes


def grid_cells(axes: list[tuple[str, list[float]]], registry=None) -> list[tuple[tuple[str, float], ...]]:
    """Every combination (the first value of each axis first: cell 0 is the reference), each checked by the
    registry as a whole (range pairs, a stage's own invariants); SweepError names the first refused cell."""
    from cyboracket_console.params import DEFAULT_REGISTRY, ParamError
    from pipeline.config import PipelineConfig

    registry = registry or DEFAULT_REGISTRY
    names = [a for a, _ in axes]
    cells = [tuple(zip(names, combo)) for combo in itertools.product(*(v for _, v in axes))]
    for cell in cells:
        try:
            registry.apply(PipelineConfig(), dict(cell), allow_text=False)
        except ParamError as exc:
            raise SweepError(f"cell {format_cell(cell)}: {exc}") from None
    return cells


def format_cell(cell: tuple[tuple[str, float], ...]) -> str:
    return " ".join(f"{n}={v:g}" for n, v in cell)


@dataclass(frozen=True, kw_only=True)
class CellStats:
    """One cell over the trials every cell has finished (paired).

    n: paired trials; hits, returns: counts; *_ci95: Wilson 95 % intervals of the rates;
    d_hit, d_return: rate difference against cell 0 [-]; hit_b/hit_c, ret_b/ret_c: discordant pairs
    (b: only this cell succeeded, c: only cell 0); p_hit, p_return: McNemar exact p-values
    """

    cell: int
    params: tuple[tuple[str, float], ...]
    n: int
    hits: int
    returns: int
    hit_ci95: tuple[float, float]
    return_ci95: tuple[float, float]
    d_hit: float
    d_return: float
    hit_b: int
    hit_c: int
    ret_b: int
    ret_c: int
    p_hit: float
    p_return: float

    def to_dict(self) -> dict:
        return {"cell": self.cell, "params": dict(self.params), "n": self.n, "hits": self.hits, "returns": self.returns,
                "hit_rate": self.hits / self.n if self.n else 0.0, "return_rate": self.returns / self.n if self.n else 0.0,
                "hit_rate_ci95": list(self.hit_ci95), "return_rate_ci95": list(self.return_ci95),
                "d_hit": self.d_hit, "d_return": self.d_return, "hit_discordant": [self.hit_b, self.hit_c],
                "return_discordant": [self.ret_b, self.ret_c], "p_hit_mcnemar": self.p_hit, "p_return_mcnemar": self.p_return}  # fmt: skip


def analyse(rows: dict[tuple[int, int], dict], cells: list[tuple[tuple[str, float], ...]]) -> list[CellStats]:
    """Per-cell statistics over the trial indices finished in every cell, paired against cell 0."""
    if not cells:
        raise SweepError("no cells")
    indices = sorted({i for (_, i) in rows})
    common = [i for i in indices if all((c, i) in rows for c in range(len(cells)))]
    ref = {i: rows[(0, i)] for i in common}
    out = []
    for c, params in enumerate(cells):
        mine = {i: rows[(c, i)] for i in common}
        n = len(common)
        hits = sum(bool(r["hit"]) for r in mine.values())
        rets = sum(bool(r["returned"]) for r in mine.values())
        hb = sum(bool(mine[i]["hit"]) and not ref[i]["hit"] for i in common)
        hc = sum(bool(ref[i]["hit"]) and not mine[i]["hit"] for i in common)
        rb = sum(bool(mine[i]["returned"]) and not ref[i]["returned"] for i in common)
        rc = sum(bool(ref[i]["returned"]) and not mine[i]["returned"] for i in common)
        out.append(CellStats(cell=c, params=params, n=n, hits=hits, returns=rets, hit_ci95=wilson_interval(hits, n),
                             return_ci95=wilson_interval(rets, n), d_hit=(hb - hc) / n if n else 0.0,
                             d_return=(rb - rc) / n if n else 0.0, hit_b=hb, hit_c=hc, ret_b=rb, ret_c=rc,
                             p_hit=mcnemar_exact_p(hb, hc), p_return=mcnemar_exact_p(rb, rc)))  # fmt: skip
    return out


def best_cell(stats: list[CellStats]) -> CellStats:
    """The cell with the most returns, then the most hits; ties go to the earlier cell (the reference first)."""
    return max(stats, key=lambda s: (s.returns, s.hits, -s.cell))


def format_table(stats: list[CellStats]) -> str:
    """The table the command prints: rates with Wilson intervals, paired differences and McNemar p vs cell 0."""
    head = f"{'cell':>4}  {'parameters':<34} {'n':>4}  {'hit':>6} {'95% CI':>13}  {'return':>6} {'95% CI':>13}  " \
           f"{'d_hit':>6} {'p':>6}  {'d_ret':>6} {'p':>6}"  # fmt: skip
    lines = [head]
    for s in stats:
        n = max(s.n, 1)
        lines.append(f"{s.cell:>4}  {format_cell(s.params):<34} {s.n:>4}  {s.hits / n:>6.1%} "
                     f"{s.hit_ci95[0]:>6.1%}-{s.hit_ci95[1]:<6.1%}  {s.returns / n:>6.1%} {s.return_ci95[0]:>6.1%}-{s.return_ci95[1]:<6.1%}  "
                     f"{s.d_hit:>+6.1%} {s.p_hit:>6.3f}  {s.d_return:>+6.1%} {s.p_return:>6.3f}")  # fmt: skip
    return "\n".join(lines)


def write_sweep_outputs(out_dir: Path, stats: list[CellStats], meta: dict) -> dict:
    """sweep.csv, sweep.json, sweep.png and best_params.json (the best cell as a console parameter set)."""
    from cyboracket_console.params import DEFAULT_REGISTRY, write_param_file
    from pipeline.config import PipelineConfig

    out_dir.mkdir(parents=True, exist_ok=True)
    names = [n for n, _ in stats[0].params]
    with open(out_dir / "sweep.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["cell", *names, "n", "hits", "hit_rate", "hit_lo", "hit_hi", "returns", "return_rate", "return_lo",
                    "return_hi", "d_hit", "p_hit_mcnemar", "d_return", "p_return_mcnemar"])  # fmt: skip
        for s in stats:
            n = max(s.n, 1)
            w.writerow([s.cell, *[v for _, v in s.params], s.n, s.hits, s.hits / n, *s.hit_ci95, s.returns, s.returns / n,
                        *s.return_ci95, s.d_hit, s.p_hit, s.d_return, s.p_return])  # fmt: skip
    best = best_cell(stats)
    config = DEFAULT_REGISTRY.apply(PipelineConfig(), dict(best.params), allow_text=False)
    write_param_file(out_dir / "best_params.json", DEFAULT_REGISTRY.to_dict(config))
    doc = {"config": meta, "cells": [s.to_dict() for s in stats], "best_cell": best.cell}
    (out_dir / "sweep.json").write_text(json.dumps(doc, indent=2) + "\n")
    _plot(out_dir / "sweep.png", stats, meta)
    return doc


def _plot(path: Path, stats: list[CellStats], meta: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = list(range(len(stats)))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(stats) + 2), 4.5))
    for key, label, color, dx in (("hit", "hit", "tab:blue", -0.1), ("return", "return", "tab:green", 0.1)):
        rates = [(s.hits if key == "hit" else s.returns) / max(s.n, 1) for s in stats]
        ci = [s.hit_ci95 if key == "hit" else s.return_ci95 for s in stats]
        err = [[r - lo for r, (lo, _) in zip(rates, ci)], [hi - r for r, (_, hi) in zip(rates, ci)]]
        ax.errorbar([i + dx for i in x], rates, yerr=err, fmt="o", color=color, capsize=3, label=f"{label} (95% Wilson)")
    ax.set_xticks(x, [format_cell(s.params).replace(" ", "\n") for s in stats], fontsize=7)
    ax.set_ylabel("rate")
    ax.set_ylim(0, 1)
    ax.set_title(f"sweep: {meta.get('preset')}/{meta.get('perception')}, seed {meta.get('seed')}, {stats[0].n} paired trials")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
