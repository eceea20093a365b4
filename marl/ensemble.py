"""A seed ensemble: the agents of several trainings deciding together.

    python -m marl.ensemble --out checkpoints/NAME.pt A.pt B.pt [C.pt ...] [--overwrite]

Every agent runs each member's local Q-network on its own observation and GRU state and acts
greedily on the members' mean Q-values: eq. (27) on the average of K estimates of the same
Q_i, as Averaged-DQN (Anschel et al. 2017) averages snapshots of one run, here across runs.
One run's Q-values are noisy against their action gaps, and different training seeds err
differently, so the mean picks the better action more often. Execution stays distributed: no
agent needs anything beyond its own input; it carries K networks and K GRU states instead of
one. The members must act alike (the same algorithm, scheme and scenario shape) and observe
with the same sensing range; their inputs may differ in the extras an agent adds
(`marl.config.InputConfig`'s flags, e.g. a GU's own service): the ensemble's agents build
every extra any member takes and each member reads its own. Their network settings may differ.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cli import ArgumentParser, csv_text, run_cli, write_atomic

# torch-backed modules are imported where they are used, so that --help answers at once.


def member_payload(path: str | Path) -> dict[str, Any]:
    """What an ensemble keeps of one training's checkpoint: its settings, scenario, counters
    and the weights it deploys (the averaged ones where the run kept an average)."""
    from marl.checkpoint import CheckpointError, deployed_agents, load_checkpoint, reading

    data = load_checkpoint(path)
    if "members" in data:
        raise CheckpointError(f"{path}: already an ensemble; list its members instead")
    with reading(f"{path}: not a usable policy checkpoint"):
        member = {"config": data["config"], "scenario": data["scenario"]}
        member["agents"] = deployed_agents(data)
    return {**member, "counters": dict(data.get("counters", {})), "source": str(path)}


def check_members(members: Sequence[dict[str, Any]]) -> None:
    """Members must observe and act alike; the first difference is named."""
    if len(members) < 2:
        raise ValueError(f"an ensemble needs at least 2 members, got {len(members)}")
    from marl.checkpoint import check_alike, how_it_observes_and_acts

    first, reference = members[0], how_it_observes_and_acts(members[0])
    if reference["algo"] == "maddpg":
        raise ValueError(f"{first['source']}: MADDPG's actors have no Q-values to average")
    # An extra input one member takes and another does not is built for both (`union_inputs`).
    shared = {
        k: v for k, v in reference.items() if not (k.startswith("inputs.") and isinstance(v, bool))
    }
    for member in members[1:]:
        theirs, sources = how_it_observes_and_acts(member), (first["source"], member["source"])
        check_alike(shared, theirs, sources, "an ensemble's members must observe and act alike")


def save_ensemble(out: str | Path, paths: Sequence[str | Path], overwrite: bool = False) -> dict:
    """Write the ensemble of the checkpoints at `paths` to `out` (atomically) and return it."""
    from marl.checkpoint import save_checkpoint

    out = Path(out)
    if out.exists() and not overwrite:
        raise ValueError(f"--out: {out} exists (pass --overwrite to replace it)")
    members = [member_payload(p) for p in paths]
    check_members(members)
    keys = {k for m in members for k in m["counters"]}
    counters = {k: sum(m["counters"].get(k, 0) for m in members) for k in sorted(keys)}
    payload = {"members": members, "counters": counters}
    save_checkpoint(out, payload)
    write_members_log(out.with_suffix(".metrics.csv"), paths)
    return payload


def write_members_log(out: Path, paths: Sequence[str | Path]) -> None:
    """The ensemble's training log: each member's run log (the metrics.csv beside its
    checkpoint) under a first column naming the member, written whole or not at all; none
    (and no older one left in its place) if a member's run directory holds no log."""
    logs = [Path(p).parent / "metrics.csv" for p in paths]
    if not all(log.is_file() for log in logs):
        out.unlink(missing_ok=True)
        return
    rows = []
    for path, log in zip(paths, logs, strict=True):
        with open(log, newline="") as f:
            rows += [{"member": str(path), **row} for row in csv.DictReader(f)]
    write_atomic(out, csv_text(rows))


def main(argv: Sequence[str] | None = None) -> int:
    parser = ArgumentParser(prog="python -m marl.ensemble", description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoints", nargs="+", help="the members: checkpoints of marl.train")
    parser.add_argument("--out", required=True, help="where the ensemble checkpoint goes")
    parser.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    args = parser.parse_args(argv)
    payload = save_ensemble(args.out, args.checkpoints, args.overwrite)
    minutes = payload["counters"].get("wall_s", 0.0) / 60
    print(
        f"wrote {args.out}: {len(payload['members'])} members, "
        f"{int(payload['counters'].get('episodes', 0))} training episodes and "
        f"{minutes:.1f} training minutes in all"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
