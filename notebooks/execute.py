"""Execute the notebooks in place, so that they are stored with their outputs and figures.

    python notebooks/execute.py [NAME ...]

Each notebook runs on its defaults (the paper scenario and the shipped checkpoints) from the
repository root. Its metadata records `source_digest`: a SHA-256 over its code cells and over
the project's code, scenarios and checkpoints, which the tests compare with the current tree,
so a stored figure is known to come from the current code. Run it after changing either.
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ("gap_and_latency", "paper_figures")
PACKAGES = ("env", "policies", "marl", "solvers", "experiments")


def source_digest(notebook) -> str:
    """SHA-256 over the notebook's code cells and every file its outputs depend on."""
    h = hashlib.sha256()
    for cell in notebook.cells:
        if cell.cell_type == "code":
            h.update(cell.source.encode())
    files = [ROOT / "cli.py"]
    for package in PACKAGES:
        files += sorted((ROOT / package).glob("*.py"))
    files += sorted((ROOT / "scenarios").glob("*.yaml")) + sorted(
        (ROOT / "checkpoints").glob("*.pt")
    )
    for path in files:
        h.update(path.relative_to(ROOT).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def execute(name: str) -> Path:
    import nbformat
    from nbclient import NotebookClient

    path = ROOT / "notebooks" / f"{name}.ipynb"
    notebook = nbformat.read(path, as_version=4)
    client = NotebookClient(
        notebook, timeout=1800, kernel_name="python3", resources={"metadata": {"path": str(ROOT)}}
    )
    client.execute()
    notebook.metadata["uav_uplink"] = {"source_digest": source_digest(notebook)}
    nbformat.write(notebook, path)
    return path


if __name__ == "__main__":
    for name in sys.argv[1:] or NOTEBOOKS:
        print(f"executed {execute(name)}", flush=True)
