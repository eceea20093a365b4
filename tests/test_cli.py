"""Every command line answers --help at once (no torch, cvxpy or matplotlib loaded before the
arguments are parsed) and documents every option."""

import json
import subprocess
import sys

import pytest

from .conftest import ROOT

COMMANDS = [
    "env.evaluate",
    "experiments.plot",
    "marl.train",
    "marl.evaluate",
    "marl.ensemble",
    "marl.distill",
    "solvers.bcd_sca",
    "experiments.compare",
    "experiments.curves",
    "experiments.diagnostics",
    "experiments.benchmarl",
]

PROBE = """
import json, runpy, sys
import cli
options = []
parse = cli.ArgumentParser.parse_args
def record(self, *args, **kwargs):
    options.extend((a.option_strings, a.help) for a in self._actions if a.option_strings)
    return parse(self, *args, **kwargs)
cli.ArgumentParser.parse_args = record
sys.argv = [sys.argv[1], "--help"]
try:
    runpy.run_module(sys.argv[0], run_name="__main__")
except SystemExit:
    pass
heavy = sorted(m for m in ("torch", "cvxpy", "matplotlib", "scipy") if m in sys.modules)
print("\\nPROBE" + json.dumps({"heavy": heavy, "options": options}))
"""


@pytest.mark.parametrize("module", COMMANDS)
def test_help_loads_nothing_heavy_and_every_option_says_what_it_is(module):
    proc = subprocess.run(
        [sys.executable, "-c", PROBE, module], capture_output=True, text=True, cwd=ROOT
    )
    assert proc.returncode == 0, proc.stderr
    usage, probe = proc.stdout.rsplit("\nPROBE", 1)
    report = json.loads(probe)
    assert usage.startswith("usage: python -m " + module)
    assert report["heavy"] == []
    undocumented = [names for names, text in report["options"] if not text]
    assert report["options"] and undocumented == []
