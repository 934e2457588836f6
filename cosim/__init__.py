"""rifi co-simulation: scenario files, the fmpy-based master, MCAP logs and the CLI.

cosim/ knows the FMUs only through fmpy and their modelDescription.xml.
"""

from cosim.errors import AlgebraicLoopError, FMUError, ScenarioError
from cosim.sim.master import RunResult, run
from cosim.scenario import Scenario

__all__ = ["Scenario", "RunResult", "run", "ScenarioError", "AlgebraicLoopError", "FMUError"]
