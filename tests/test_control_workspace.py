"""Goals checked against the hand's workspace (beltgrip.control.workspace) wherever a goal
enters: Controller.set_goal, the controller's parameters (the lock-step loop's too), a
pipeline file, --goal-deg. The node's side is in test_control_node.py."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from test_control_controller import hand_state, observation, rect

from beltgrip.control.controller import Controller, ControllerParams
from beltgrip.control.workspace import THETA_GOAL_MAX_RAD, goal_problem
from beltgrip.hand import DEFAULT_HAND_FILE, ConfigError, load_hand
from beltgrip.lockstep import Lockstep
from beltgrip.perception.pipeline import PerceptionParams
from beltgrip.pipeline import load_pipeline
from beltgrip.schemas.messages import Goal, Header

HAND = load_hand()
H = Header(seq=0, stamp_ns=0)


@pytest.mark.parametrize(
    ("x", "y", "theta", "named"),
    [
        (1e300, -41.0, 0.0, "x_mm = 1e+300 is outside [-30, 30] mm"),  # issue 18's goal
        (-30.5, -41.0, 0.0, "x_mm"),  # past the left finger at its widest
        (0.0, 0.0, 0.0, "y_mm = 0 is outside [-69.5, -12.5] mm"),  # above the belts
        (0.0, -70.0, 0.0, "y_mm"),  # below them
        (0.0, -41.0, THETA_GOAL_MAX_RAD * 1.01, "theta_rad"),
        (0.0, -41.0, -360.0, "10 revolutions"),  # 360 deg sent as rad
        (math.nan, -41.0, 0.0, "x_mm must be finite"),
        (0.0, -41.0, math.inf, "theta_rad must be finite"),
    ],
)
def test_a_goal_outside_the_workspace_is_refused_naming_the_bound(
    x: float, y: float, theta: float, named: str
) -> None:
    problem = goal_problem(HAND, x, y, theta)
    assert problem is not None and named in problem, problem


@pytest.mark.parametrize(
    ("x", "y", "theta"),
    [
        (0.0, -41.0, 2 * math.pi),  # the paper's Table 2 goal, one revolution
        (30.0, -12.5, -THETA_GOAL_MAX_RAD),  # the edges are inside
        (-30.0, -69.5, THETA_GOAL_MAX_RAD),
    ],
)
def test_goals_the_hand_can_pursue_pass(x: float, y: float, theta: float) -> None:
    assert goal_problem(HAND, x, y, theta) is None


def test_set_goal_refuses_an_absurd_goal_and_keeps_planning_with_the_old_one() -> None:
    """x = 1e300 mm was taken: the belts ran at -64 mm/s and the object was lost."""
    c, ref = Controller(ControllerParams(), HAND), Controller(ControllerParams(), HAND)
    with pytest.raises(ValueError, match="x_mm = 1e\\+300"):
        c.set_goal(Goal(header=H, x_mm=1e300, y_mm=-41.0, theta_rad=0.0))
    obs, hs = observation(0, rect(0.3, c=(1.0, -43.0)), 0.0), hand_state()
    assert c.step(obs, hs) == ref.step(obs, hs)


def test_controller_and_lockstep_refuse_goal_params_outside_the_workspace() -> None:
    bad = ControllerParams(Y_goal_mm=0.0)  # finite, so the params alone cannot tell
    with pytest.raises(ValueError, match="Y_goal_mm.*y_mm = 0 is outside"):
        Controller(bad, HAND)
    with pytest.raises(ValueError, match="y_mm = 0 is outside"):
        Lockstep(PerceptionParams(), bad, HAND, 8)


def test_a_pipeline_file_with_an_absurd_goal_is_a_config_error(tmp_path: Path) -> None:
    doc = {
        "hand": str(DEFAULT_HAND_FILE),
        "nodes": {"ctl": {"type": "controller", "params": {"X_goal_mm": 1e300}}},
    }
    path = tmp_path / "p.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="nodes.ctl.params.*x_mm = 1e\\+300 is outside"):
        load_pipeline(path)
