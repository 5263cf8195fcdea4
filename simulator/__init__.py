"""Physics simulator of a passive DW1000 UWB mesh: a person walks, the links report CIRs.

    from pcc.simulator import load_scenario, load_person, MeshSimulator, simulate_recording

See simulator/README.md for the model, its parameter values and their sources.
"""

from pcc.simulator.config import (
    Person,
    Scenario,
    available_people,
    available_scenarios,
    load_person,
    load_scenario,
)
from pcc.simulator.mesh import Impairments, LinkReports, MeshSimulator
from pcc.simulator.motion import Walk, Walker
from pcc.simulator.recording import simulate_recording, write_simulation

__all__ = [
    "Impairments",
    "LinkReports",
    "MeshSimulator",
    "Person",
    "Scenario",
    "Walk",
    "Walker",
    "available_people",
    "available_scenarios",
    "load_person",
    "load_scenario",
    "simulate_recording",
    "write_simulation",
]
