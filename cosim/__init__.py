"""rifi co-simulation: scenario files, the fmpy-based master, MCAP logs and the CLI.

cosim/ knows the FMUs only through fmpy and their modelDescription.xml.

The public names are imported when first used (PEP 562): importing a submodule, as the
`rifi` command does (cosim.cli), costs no numpy or fmpy, so that the command installs its
signal handlers before the slow imports (docs/cli.md, Signals).
"""

__all__ = ["Scenario", "RunResult", "run", "ScenarioError", "AlgebraicLoopError", "FMUError"]

_WHERE = {"Scenario": "cosim.scenario", "RunResult": "cosim.sim.master", "run": "cosim.sim.master",
          "ScenarioError": "cosim.errors", "AlgebraicLoopError": "cosim.errors",
          "FMUError": "cosim.errors"}


def __getattr__(name):
    if name not in _WHERE:
        raise AttributeError(f"module 'cosim' has no attribute {name!r}")
    import importlib
    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))

