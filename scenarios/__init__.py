"""Scenarios: the paper's section VIII test cases as data, and their strict loader.

One TOML file per scenario ships in this package (``list_scenarios()``); a
scenario is loaded by name or path into a validated, frozen :class:`Scenario`
that a runner can fly as is. Missions beyond the paper (paths, the planner's
cases) ship beside them in ``missions/`` (``list_missions()``). Frame: ENU mission
frame, metres and seconds.
"""

from scenarios.errors import ScenarioError
from scenarios.schema import (
    Scenario,
    list_missions,
    list_scenarios,
    load_scenario,
    scenario_path,
)

__all__ = [
    "Scenario",
    "ScenarioError",
    "list_missions",
    "list_scenarios",
    "load_scenario",
    "scenario_path",
]
