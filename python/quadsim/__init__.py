"""quadsim: bring your own controller to a quadsim run (docs/BRING-YOUR-OWN.md).

``quadsim.contract`` is the wire contract as ctypes structures; ``quadsim.run`` runs a
control law as the run's controller process, in place of controller-proc."""

from . import contract
from .controller import (Controller, FleetCommand, FleetController, FleetReference, FleetState, Reference,
                         RunError, State, main, run)
from .scenario import Scenario, ScenarioError, Vehicle

__all__ = ["contract", "Controller", "FleetCommand", "FleetController", "FleetReference", "FleetState",
           "Reference", "RunError", "State", "main", "run",
           "Scenario", "ScenarioError", "Vehicle"]
__version__ = "0.1.0"
