"""The safety filter leaves the paper's cases alone: every command passes unchanged.

Nowhere in Cases I-V do two agents or an agent and an obstacle come near the
filter's limits, so its output must be the law's command bit for bit, and
``swarm scenario reproduce`` prints the table it printed before the filter.
"""

import dataclasses

import numpy as np
import pytest

from scenarios import list_scenarios, load_scenario
from scenarios.runner import run_scenario
from swarm_core import SafetyParams


@pytest.mark.parametrize("name", list_scenarios())
def test_the_filter_changes_no_command_of_the_paper(name):
    s = load_scenario(name)
    assert s.params.safety.enabled  # the files keep the default
    on = run_scenario(s, backend="quad")
    np.testing.assert_array_equal(on.cmd_enu_mps, on.law_cmd_enu_mps)
    off = run_scenario(
        s, backend="quad", params=dataclasses.replace(s.params, safety=SafetyParams(enabled=False))
    )
    assert off.law_cmd_enu_mps is None
    np.testing.assert_array_equal(on.pos_enu_m, off.pos_enu_m)
