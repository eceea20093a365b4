"""Execute the notebooks in place, so that they are stored with their outputs and figures, or
check that the stored outputs are what the current code shows.

    python notebooks/execute.py [NAME ...]           execute and store
    python notebooks/execute.py --check [NAME ...]   execute in memory; exit 1 if stale

Each notebook runs on its defaults (the paper scenario and the shipped checkpoints) from the
repository root. `--check` compares what a fresh execution shows with what is stored, cell by
cell: the text outputs with every duration masked (solve times and latencies differ from run to
run) and the figures by their pixel size, and names the first cell that differs. A code change
that does not change what a notebook shows therefore needs no re-execution.
"""

from __future__ import annotations

import argparse
import re
import struct
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ("gap_and_latency", "paper_figures")
# A duration as the notebooks print one: "17.32 s", "(1.4 s)", "1.0 ms", "375 us", "40.2 CPU
# s", and what is counted in one ("= 14,004 team slots"); and the padding of a table's column,
# whose width follows the durations in it.
DURATION = re.compile(r"\d[\d,]*(?:\.\d+)?\s*(?:CPU s|s|ms|us|team slots)\b")
PADDING = re.compile(r"[ \t]+")


def shown(notebook) -> list[list[str]]:
    """What each code cell shows: its text outputs with durations masked, and each figure as
    its pixel size (a column's padding is one space)."""
    import base64

    cells = []
    for cell in notebook.cells:
        if cell.cell_type != "code":
            continue
        parts = []
        for output in cell.get("outputs", []):
            data = output.get("data", {})
            if "image/png" in data:
                png = base64.b64decode(data["image/png"])
                width, height = struct.unpack(">II", png[16:24])  # the IHDR chunk
                parts.append(f"<figure {width}x{height}>")
            text = output.get("text") or data.get("text/plain", "")
            if "image/png" not in data and text:
                parts.append(PADDING.sub(" ", DURATION.sub("<duration>", "".join(text))))
        cells.append(parts)
    return cells


def first_difference(stored, fresh) -> str | None:
    """Where two notebooks' `shown` differ first (a cell and a line), or None."""
    for index, (old, new) in enumerate(zip(shown(stored), shown(fresh), strict=True)):
        if old != new:
            lines = [
                (a, b)
                for a, b in zip(
                    "\n".join(old).splitlines(), "\n".join(new).splitlines(), strict=False
                )
                if a != b
            ]
            # Quoted alike whatever the line holds (repr would switch quotes on an apostrophe).
            detail = f": stored '{lines[0][0]}', now '{lines[0][1]}'" if lines else ""
            return f"code cell {index + 1}{detail}"
    return None


def execute(name: str, store: bool = True):
    """Run notebook `name` from the repository root; write it back with its outputs when
    `store`. Returns (stored notebook, executed notebook)."""
    import copy

    import nbformat
    from nbclient import NotebookClient

    path = ROOT / "notebooks" / f"{name}.ipynb"
    stored = nbformat.read(path, as_version=4)
    notebook = copy.deepcopy(stored)
    for cell in notebook.cells:  # from scratch, not on top of the stored outputs
        if cell.cell_type == "code":
            cell.outputs = []
    client = NotebookClient(
        notebook, timeout=1800, kernel_name="python3", resources={"metadata": {"path": str(ROOT)}}
    )
    client.execute()
    if store:
        nbformat.write(notebook, path)
    return stored, notebook


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python notebooks/execute.py", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument(
        "names", nargs="*", metavar="NAME", help=f"notebooks (default: {', '.join(NOTEBOOKS)})"
    )
    parser.add_argument(
        "--check",
        action="store_true",
        help="execute without storing; exit 1 if a stored output is not what the code shows",
    )
    args = parser.parse_args(argv)
    unknown = sorted(set(args.names) - set(NOTEBOOKS))
    if unknown:
        parser.error(f"unknown notebook {unknown[0]!r}; notebooks: {', '.join(NOTEBOOKS)}")
    stale = 0
    for name in args.names or NOTEBOOKS:
        stored, fresh = execute(name, store=not args.check)
        if not args.check:
            print(f"executed notebooks/{name}.ipynb", flush=True)
            continue
        where = first_difference(stored, fresh)
        stale += where is not None
        print(f"notebooks/{name}.ipynb: " + (f"stale at {where}" if where else "fresh"))
    if stale:
        print("run `python notebooks/execute.py` to store what the code shows", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    raise SystemExit(main())
