"""NUDGE_Z: move the TCP straight up or down by a few millimetres (an action added from outside the package).

The whole action: its declaration and its script. Add it to a config by listing this file in
``robot.yaml: action_modules`` and giving its new parameter a bound (``plan_bounds: nudge_mm: [-40, 40]``);
``examples/03_add_an_action.py`` does both in a temporary copy of the config, and ``tests/test_actions.py``
validates, compiles, renders and runs it on scripted ports and in the twin.
"""

from arrc_bt.actions import ActionDef, Param, common


def nudge_z(ex, step):
    """A generator: each ``yield`` is one control tick; ``ex.move`` streams a gated, ruckig-shaped motion."""
    goal = ex.tcp()
    goal[2, 3] += step.params["dz_mm"]
    yield from ex.move(ex.gated_line(goal, step.params["speed_mm_s"]), f"nudge {step.params['dz_mm']:g} mm")


ACTION = ActionDef(
    "NUDGE_Z", "Move the TCP straight up or down by a few millimetres.",
    common(dz_mm=Param("number", "how far to move (up is positive)", "mm", "plan_bounds.nudge_mm", required=True),
           speed_mm_s=Param("number", "TCP speed", "mm/s", ("plan_bounds.min_speed_mm_s", "limits.max_tcp_speed_mm_s"),
                            default=20.0)),
    nudge_z)
