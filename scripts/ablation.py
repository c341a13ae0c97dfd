"""What each lever of issue 10 gives: `lbmpc reproduce` of several recipes on the same plants, seeds and noise.

    .venv/bin/python scripts/ablation.py --seeds 5 --out results/ablation            # every recipe
    .venv/bin/python scripts/ablation.py --seeds 2 --only paper paper_model_ref ...  # some of them
    .venv/bin/python scripts/ablation.py --trajectories validation ...               # on random validation paths

Every recipe is a config file (configs/paper.toml unless named) with a few keys changed (RECIPES below); each
recipe writes its own folder OUT/NAME (results.json, report.md, figures). A recipe whose config is that of a
results.json in OUT is not run again (its git revision stays in the table). Then OUT/ablation.json and OUT/ablation.md:
per recipe, level and trajectory, the gap closure G (mean, spread, range), in how many runs LB-MPC beats nominal
MPC, the worst LB-MPC / nominal MPC ratio and the mean tip RMSE of LB-MPC, nominal MPC and the oracle.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tqdm import tqdm

REPO = Path(__file__).resolve().parent.parent
PAPER = REPO / "configs" / "paper.toml"

RECOMMENDED = REPO / "configs" / "recommended.toml"

#: name -> (what it changes against the paper's recipe, {table: {key: value}} on top of configs/paper.toml, or on
#: top of the file named under "file")
RECIPES: dict[str, tuple[str, dict]] = {
    "recommended": ("configs/recommended.toml", {"file": RECOMMENDED}),
    "recommended_osqp": (
        "configs/recommended.toml with OSQP as the QP solver (default: the active-set solver)",
        {"file": RECOMMENDED, "mpc": {"qp_solver": "osqp"}},
    ),
    "paper": ("the paper: 2 x 512 LSTM on the cosine excitation, nominal reference", {}),
    "paper_float32": (
        "the paper's recipe, the LSTM's weights in float32 (default: bfloat16)",
        {"model": {"precision": "float32"}},
    ),
    "paper_model_ref": (
        "the paper's LSTM, reference motion of nominal + LSTM",
        {"experiment": {"lbmpc_reference": "model"}},
    ),
    "paper_lstm64": ("the paper's recipe with a 2 x 64 LSTM", {"model": {"hidden": 64}}),
    "lstm64_state_closed_loop_model_ref": (
        '2 x 64 LSTM, "state" features, closed-loop data, reference of its model',
        {
            "model": {"hidden": 64},
            "data": {"feature_set": "state", "source": "closed_loop"},
            "experiment": {"lbmpc_reference": "model"},
        },
    ),
    "linear_paper_model_ref": (
        "linear residual (36 physics features) on the cosine excitation, reference of its model",
        {"model": {"kind": "linear"}, "experiment": {"lbmpc_reference": "model"}},
    ),
    "linear_closed_loop_model_ref": (
        "linear residual on closed-loop data, reference of its model",
        {"model": {"kind": "linear"}, "data": {"source": "closed_loop"}, "experiment": {"lbmpc_reference": "model"}},
    ),
    "parametric_paper_model_ref": (
        "fitted arm parameters on the cosine excitation, reference of the fitted arm (= configs/recommended.toml)",
        {"model": {"kind": "parametric"}, "experiment": {"lbmpc_reference": "model"}},
    ),
    "physics_paper_model_ref": (
        "the arm with fitted inertias, friction and gravity, its own reference, no gate (= recommended without it)",
        {"model": {"kind": "physics"}, "experiment": {"lbmpc_reference": "model"}},
    ),
    "hybrid_paper_model_ref": (
        "physics plus a linear residual on its remaining error, its own reference, no gate",
        {"model": {"kind": "hybrid"}, "experiment": {"lbmpc_reference": "model"}},
    ),
    "physics_lstm64_state_paper_model_ref": (
        'physics plus a 2 x 64 LSTM ("state" features) on its remaining error, its own reference, no gate',
        {
            "model": {"kind": "physics_lstm", "hidden": 64},
            "data": {"feature_set": "state"},
            "experiment": {"lbmpc_reference": "model"},
        },
    ),
    "parametric_closed_loop_nominal_ref": (
        "fitted arm parameters on closed-loop data, in the horizon only (nominal reference)",
        {"model": {"kind": "parametric"}, "data": {"source": "closed_loop"}},
    ),
    "parametric_closed_loop_model_ref": (
        "fitted arm parameters on closed-loop data, reference of the fitted arm",
        {
            "model": {"kind": "parametric"},
            "data": {"source": "closed_loop"},
            "experiment": {"lbmpc_reference": "model"},
        },
    ),
    "parametric_closed_loop_rounds1_model_ref": (
        "as above, one more round of data from the fitted model's LB-MPC and a refit",
        {
            "model": {"kind": "parametric"},
            "data": {"source": "closed_loop", "rounds": 1},
            "experiment": {"lbmpc_reference": "model"},
        },
    ),
}

CONTROLLERS = ("lbmpc", "mpc", "oracle")  # the oracle is absent for plant families without an exact one
TABLES = {"levels": "circle", "heldout": "figure eight", "validation": "validation paths"}


def recipe_config(name: str, seeds: int, trajectories: str, levels: list[float] | None):
    from lbmpc.config import load

    changes = dict(RECIPES[name][1])
    base = changes.pop("file", PAPER)
    overrides = {table: dict(values) for table, values in changes.items()}
    experiment = overrides.setdefault("experiment", {})
    experiment.update({"seeds": seeds, "trajectories": trajectories})
    if levels:
        experiment["levels"] = tuple(levels)
    return load(base, overrides)


def same_config(a, b) -> bool:
    """The same values in every table (as written to results.json)."""
    return json.dumps(a.as_dict(), sort_keys=True) == json.dumps(b.as_dict(), sort_keys=True)


def run_recipe(name: str, config, out: Path, plants: list[str], progress: bool = False, workers: int = 1) -> dict:
    """The results of `name` in out/name; reused when it, or another recipe's folder in out, has this config and
    these plant families."""
    from lbmpc.config import Config
    from lbmpc.experiments import reproduce

    for stored in [out / name / "results.json", *sorted(out.glob("*/results.json"))]:
        if stored.exists():
            results = json.loads(stored.read_text())
            same_plants = results.get("plant_families", ["parametric"]) == list(plants)
            if same_plants and same_config(Config().with_values(results["config"]), config):  # new keys: defaults
                return results
    return reproduce(config, out / name, progress=progress, plants=plants, workers=workers)


def summarize(name: str, results: dict) -> list[dict]:
    rows = []
    plants = results.get("plants", {"parametric": results})
    for family, tables in plants.items():
        for table, trajectory in TABLES.items():
            for level, entry in tables.get(table, {}).items():
                g = entry["gap_closed"]
                rows.append(
                    {
                        "recipe": name,
                        "family": family,
                        "trajectory": trajectory,
                        "level": level,
                        "gap_closed": g,
                        "rmse_mm": {
                            c: 1e3 * entry[c]["rmse"] if c in entry else None for c in ("lbmpc", "mpc", "oracle")
                        },
                        "lbmpc_step_us_mean": entry["lbmpc"]["step_us_mean"],
                        "wall_time_s": results["wall_time_s"],
                        "git_revision": results["git_revision"],
                    }
                )
    return rows


def markdown(rows: list[dict], seeds: int) -> str:
    def num(v):
        return "n/a" if v is None else f"{v:.2f}"

    lines = [
        f"Seeds 0..{seeds - 1} per level; G = (RMSE nominal MPC - RMSE LB-MPC) / (RMSE nominal MPC - RMSE oracle).",
        "",
        "| recipe | plant family | trajectory | level | G mean +- std (min .. max) | beats MPC | worst LB-MPC / MPC | "
        "RMSE LB-MPC / MPC / oracle [mm] | revision |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        g, e = r["gap_closed"], r["rmse_mm"]
        oracle = "none" if e["oracle"] is None else f"{e['oracle']:.2f}"
        lines.append(
            f"| {r['recipe']} | {r['family']} | {r['trajectory']} | {r['level']} | {num(g['mean'])} +- "
            f"{num(g['std'])} ({num(g['min'])} .. {num(g['max'])}) | {g['lbmpc_beats_mpc']} of {g['runs']} | "
            f"{g['worst_lbmpc_over_mpc']:.2f} | {e['lbmpc']:.2f} / {e['mpc']:.2f} / {oracle} | `{r['git_revision']}` |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0 .. SEEDS-1 per level (default 5)")
    parser.add_argument("--levels", type=float, nargs="+", default=None, help="default: configs/paper.toml's")
    parser.add_argument("--only", nargs="+", choices=sorted(RECIPES), default=None, help="these recipes only")
    parser.add_argument("--trajectories", choices=("evaluation", "validation"), default="evaluation")
    parser.add_argument("--out", type=Path, default=REPO / "results" / "ablation")
    parser.add_argument("--plants", nargs="+", default=["parametric"], metavar="FAMILY",
                        help="plant families (lbmpc reproduce --plants; default: parametric)")  # fmt: skip
    parser.add_argument("--workers", type=int, default=1, help="worker processes per recipe (default 1)")
    parser.add_argument("--progress", action="store_true", help="progress bars of every run, not only per recipe")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds: expected an integer >= 1, got {args.seeds}")
    names = args.only or list(RECIPES)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in tqdm(names, desc="recipes", unit="recipe"):
        config = recipe_config(name, args.seeds, args.trajectories, args.levels)
        rows += summarize(name, run_recipe(name, config, args.out, args.plants, args.progress, args.workers))
    (args.out / "ablation.json").write_text(json.dumps({"recipes": {n: RECIPES[n][0] for n in names}, "rows": rows},
                                                       indent=2) + "\n")  # fmt: skip
    table = markdown(rows, args.seeds)
    (args.out / "ablation.md").write_text(table)
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
