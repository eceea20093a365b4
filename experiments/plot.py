"""`python -m experiments.plot --scenario S --plan P.npz [--out DIR]`: draw any plan.

Writes `trajectories.png` (where each UAV flies) and `association_power.png` (which UAV each GU
asks for and at what power, slot by slot) into DIR, titled with the plan's Gamma_f as the
evaluator scores it against the scenario.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from cli import ArgumentParser, run_cli


def main(argv: Sequence[str] | None = None) -> int:
    parser = ArgumentParser(prog="python -m experiments.plot", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", required=True, help="scenario YAML the plan was made for")
    parser.add_argument("--plan", required=True, help="plan .npz (docs/model.md, 'Plans')")
    parser.add_argument("--out", default="results/plot", help="folder for the two PNG files")
    args = parser.parse_args(argv)
    # Imported after parsing: --help and argument errors answer without loading torch.
    from env import evaluate_plan, load_plan, load_scenario
    from experiments import figures

    scenario = load_scenario(args.scenario)
    plan = load_plan(args.plan, scenario)
    metrics = evaluate_plan(scenario, plan)
    name = f"{Path(args.plan).name}: {metrics.fairness_weighted_gbit:.1f} Gbit"
    if metrics.violations:
        name += f" ({len(metrics.violations)} violations)"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    written = [
        figures.plot_trajectories({name: plan}, scenario.area, out / "trajectories.png"),
        figures.plot_association_power({name: plan}, scenario.p_max, out / "association_power.png"),
    ]
    print("written: " + ", ".join(str(p) for p in written))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
