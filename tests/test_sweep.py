"""Paired sweeps: McNemar's exact test, the grid from registry names, the paired table, the CLI end to end."""
from __future__ import annotations

import csv
import json
import math

import pytest

from sim.sweep import SweepError, analyse, best_cell, grid_cells, mcnemar_exact_p, parse_sets


def test_mcnemar_exact_p_matches_the_binomial_tail():
    # b = 0, c = 6: P = 2 * 0.5^6; b = 1, c = 9: P = 2 * (1 + 10) / 2^10; b = c: no evidence.
    assert mcnemar_exact_p(0, 6) == pytest.approx(2 / 64)
    assert mcnemar_exact_p(9, 1) == pytest.approx(22 / 1024)
    assert mcnemar_exact_p(5, 5) == 1.0 and mcnemar_exact_p(0, 0) == 1.0
    # Large counts: the normal approximation of the binomial tail (continuity-corrected) is close.
    b, c = 400, 480
    z = (abs(b - c) - 1) / math.sqrt(b + c)
    assert mcnemar_exact_p(b, c) == pytest.approx(math.erfc(z / math.sqrt(2)), rel=0.05)
    scipy_stats = pytest.importorskip("scipy.stats")
    for b, c in ((3, 11), (17, 4), (0, 1), (120, 151)):
        assert mcnemar_exact_p(b, c) == pytest.approx(scipy_stats.binomtest(b, b + c, 0.5).pvalue, rel=1e-9)


def test_sets_take_registry_names_or_paths_and_refuse_bad_values():
    axes = parse_sets(["swing_lead=0.3,0.35", "prediction.hit_height_m=1.0,1.1"])
    assert axes == [("swing_lead", [0.3, 0.35]), ("hit_height", [1.0, 1.1])]
    cells = grid_cells(axes)
    assert cells[0] == (("swing_lead", 0.3), ("hit_height", 1.0)) and len(cells) == 4
    with pytest.raises(SweepError, match="unknown parameter"):
        parse_sets(["planner.no_such_thing=1,2"])
    with pytest.raises(SweepError, match="outside"):
        parse_sets(["swing_lead=0.3,5.0"])
    with pytest.raises(SweepError, match="NAME=V1"):
        parse_sets(["swing_lead"])
    with pytest.raises(SweepError, match="below"):  # the registry's range pair: min must stay below max
        grid_cells(parse_sets(["reaction_window_min=0.2,0.9", "reaction_window_max=0.5"]))


def _row(hit: bool, ret: bool) -> dict:
    return {"hit": hit, "returned": ret}


def test_paired_analysis_counts_discordant_trials_against_the_first_cell():
    cells = [(("swing_lead", 0.3),), (("swing_lead", 0.35),)]
    ref = [(1, 0), (1, 1), (0, 0), (0, 0), (1, 0), (0, 0)]
    new = [(1, 1), (0, 0), (1, 1), (1, 0), (1, 1), (0, 0)]
    rows = {(0, i): _row(*map(bool, r)) for i, r in enumerate(ref)}
    rows |= {(1, i): _row(*map(bool, r)) for i, r in enumerate(new)}
    rows[(1, 6)] = _row(True, True)  # trial 6 only in cell 1: not paired, left out
    s0, s1 = analyse(rows, cells)
    assert s0.n == s1.n == 6
    assert (s0.hits, s0.returns, s1.hits, s1.returns) == (3, 1, 4, 3)
    assert (s1.hit_b, s1.hit_c) == (2, 1) and (s1.ret_b, s1.ret_c) == (3, 1)
    assert s1.d_hit == pytest.approx(1 / 6) and s1.d_return == pytest.approx(2 / 6)
    assert s1.p_return == pytest.approx(2 * 5 / 16)  # Bin(4, 1/2): P(X <= 1) = 5/16
    assert s0.d_hit == 0 and s0.p_hit == 1.0
    assert best_cell([s0, s1]).cell == 1


@pytest.mark.slow
def test_sweep_cli_runs_every_cell_on_the_same_trials_and_saves_the_best(tmp_path, capsys):
    from cyboracket_console.cli import main
    from cyboracket_console.params import DEFAULT_REGISTRY, ParamRegistry
    from sim.parallel import InProcessBackend, WorkerSetup, make_tasks, run_tasks, sample_launches
    from sim.evaluation import EvalConfig, PerceptionConfig

    default_lead = DEFAULT_REGISTRY.spec("swing_lead").default
    out, params_dir = tmp_path / "sweep", tmp_path / "params"
    argv = ["sweep", "--set", f"swing_lead={default_lead:g},0.6", "--trials", "2", "--seed", "5", "--workers", "1",
            "--out", str(out), "--save-best", "from sweep", "--params-dir", str(params_dir), "--json"]  # fmt: skip
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [c["params"] for c in doc["cells"]] == [{"swing_lead": default_lead}, {"swing_lead": 0.6}]
    rows = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    assert sorted((r["cell"], r["index"]) for r in rows) == [(0, 0), (0, 1), (1, 0), (1, 1)]
    for i in (0, 1):  # the same launch in both cells
        assert [r["launch"] for r in rows if r["index"] == i][0] == [r["launch"] for r in rows if r["index"] == i][1]
    # The reference cell is the default configuration: its trials are `eval`'s trials of the same seed.
    config = EvalConfig(trials=2, seed=5, perception=PerceptionConfig(mode="noisy"))
    ref, _ = run_tasks(InProcessBackend(), WorkerSetup(seed=5), config, make_tasks(sample_launches(config), [()]))
    keys = ("hit", "returned", "reason", "sim_time_s", "measurements")
    assert {r["index"]: [r[k] for k in keys] for r in rows if r["cell"] == 0} == {r["index"]: [r[k] for k in keys] for r in ref}
    with open(out / "sweep.csv") as f:
        table = list(csv.DictReader(f))
    assert [float(t["swing_lead"]) for t in table] == [default_lead, 0.6] and all(int(t["n"]) == 2 for t in table)
    assert (out / "sweep.png").stat().st_size > 1000
    best = doc["cells"][doc["best_cell"]]["params"]["swing_lead"]
    # best_params.json and the saved set are parameter sets the console's registry loads.
    for path in (out / "best_params.json", params_dir / "fromsweep.json"):
        cfg = ParamRegistry().load(path)
        assert DEFAULT_REGISTRY.values(cfg)["swing_lead"] == pytest.approx(best)
    # Resume after losing the last trial: it is run again, the others are kept.
    (out / "trials.jsonl").write_text("\n".join(json.dumps(r) for r in rows[:3]) + "\n")
    assert main(["sweep", "--resume", str(out), "--workers", "1"]) == 0
    again = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    assert len(again) == 4 and again[:3] == rows[:3]
    assert {(r["cell"], r["index"]): r["hit"] for r in again} == {(r["cell"], r["index"]): r["hit"] for r in rows}


def test_sweep_cli_refuses_an_unknown_parameter(tmp_path, capsys):
    from cyboracket_console.cli import main

    assert main(["sweep", "--set", "warp_factor=1,2", "--out", str(tmp_path / "s")]) == 2
    assert "unknown parameter" in capsys.readouterr().err
