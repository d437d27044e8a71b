"""Moving a bystander out of the way: the offline planner's answer to a collision refusal.

The swept-volume check refuses a move before it starts and names what is in the way ("... would put the held
screwdriver 31 mm into the can at (609, 22, 97) mm ..."). The actions have already tried their own ways round
(other hover heights, openings, grasp offsets); what is left to the planner is what the plan language allows:
when the obstacle is a tagged, graspable object that the plan is not about (not one of its targets, not a
destination), pick it up, put it down on the table away from the blocked move (``PLACE_ON`` the table with
``away_from``: as far from that move's object and from everything the rest of the plan needs as the fingers,
body or camera housing reach where they come down to its top there), and try the blocked part of the plan
again. If the gripper holds something at the refusal (the lowering into the tray was blocked), that is put down
on the table first and picked up again afterwards.

Bounded by ``config/planning.yaml`` ``offline.move_aside`` (on/off) and ``offline.move_aside_max`` (how many
objects one run may move); an object already moved is never moved again. Every refusal to move one says why,
naming the object.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

from arrc_bt.config import Config

#: The obstacles a swept-volume refusal names (``arrc_bt.safety.collision.Contact.text``): "… 31 mm into the can
#: at (…)", "… within 2 mm of the bottle at (…)", and the descent's other grasps ("the left finger would meet the
#: block"); a container's wall is its label's ("the tray's wall").
_CONTACT = re.compile(r"(?:\d+ mm into|within \d+ mm of|would meet) the ([a-z0-9_]+)(?:'s wall)?\b")
#: The plan's note that records what was moved aside so far (read back from the failed plan's reasoning).
MOVED_NOTE = "moved aside so far:"
_MOVED = re.compile(re.escape(MOVED_NOTE) + r" ([a-z0-9_, ]+)")
#: The table as a PLACE_ON target (``arrc_bt.actions.place_on.TABLE``).
TABLE = "table"
#: The steps whose target is the object of the move they make.
_ABOUT = ("APPROACH_OBJECT", "DESCEND_TO_GRASP", "PLACE_ON", "SCAN_AREA")


def blockers(reason: str) -> list[str]:
    """The labels of the obstacles a collision refusal names, first named first; none when it is no collision
    or names only obstacles with no label (the table, something seen only in depth)."""
    return list(dict.fromkeys(m.group(1) for m in _CONTACT.finditer(reason) if m.group(1) != TABLE))


def moved_so_far(reasoning: str) -> list[str]:
    """The objects earlier move-asides of this run moved (the failed plan's note)."""
    m = _MOVED.search(reasoning or "")
    return [x.strip() for x in m.group(1).split(",") if x.strip()] if m else []


def held_at(steps: Sequence[Mapping[str, Any]], idx: int, held: str | None) -> str | None:
    """What the gripper holds when step ``idx`` starts (``held``: at the plan's start)."""
    last = None
    for s in steps[:idx]:
        if s["action"] == "DESCEND_TO_GRASP":
            last = s["params"].get("target")
        elif s["action"] == "CLOSE_GRIPPER":
            held = last
        elif s["action"] == "OPEN_GRIPPER":
            held = None
    return held


def plan_objects(steps: Sequence[Mapping[str, Any]]) -> set[str]:
    """Every object the plan is about: what it scans for, approaches, grasps or places onto."""
    return {str(s["params"]["target"]) for s in steps if s["action"] in _ABOUT and s["params"].get("target")}


def why_not(label: str, steps: Sequence[Mapping[str, Any]], world: Sequence[Mapping[str, Any]],
            catalogue: Mapping[str, Any], config: Config, moved: Sequence[str]) -> str | None:
    """Why the obstacle ``label`` cannot be moved aside (a clause for the failure message), or None when it can."""
    from arrc_bt import grasping
    from arrc_bt.objects import load_objects

    off = config.planning.offline
    if not off.move_aside:
        return "moving it aside is off (config/planning.yaml offline.move_aside)"
    if label in moved:
        return "it was moved aside already and is still in the way"
    if label in plan_objects(steps):
        dests = {s["params"].get("target") for s in steps if s["action"] == "PLACE_ON"}
        return "it is the destination" if label in dests else "the plan itself moves it (one of its targets)"
    role = (catalogue.get(label) or {}).get("role", "object")
    if role not in ("object", "clutter"):
        return f"it is not movable (role {role} in config/objects.yaml)"
    if len(moved) >= off.move_aside_max:
        return (f"{len(moved)} object(s) were moved aside already, the most config/planning.yaml "
                f"offline.move_aside_max allows ({off.move_aside_max})")
    row = next((r for r in world if r.get("label") == label), None)
    if row is None:
        return "the cell has not seen its tag (it cannot be grasped by what it does not see)"
    if row.get("reachable") is False:
        return f"it is out of reach ({row.get('reason') or 'outside the workspace'})"
    spec = load_objects(config.objects_file).objects.get(label)
    if spec is None or grasping.best(spec, config) is None:
        return "no grasp from above fits it within the gripper's stroke"
    return None


def restart_at(steps: Sequence[Mapping[str, Any]], idx: int, held: str | None) -> int:
    """Where the plan resumes once the way is clear: the approach of what is held (it was put down to free the
    gripper), else the approach of the grasp the refused step belongs to, else the refused step."""
    if held is not None:
        return next((i for i in range(idx, -1, -1) if steps[i]["action"] == "APPROACH_OBJECT"
                     and steps[i]["params"].get("target") == held), -1)
    if steps[idx]["action"] in ("DESCEND_TO_GRASP", "CLOSE_GRIPPER"):
        for i in range(idx - 1, -1, -1):
            if steps[i]["action"] == "APPROACH_OBJECT":
                return i
            if steps[i]["action"] in ("OPEN_GRIPPER", "PLACE_ON"):
                break
    return idx


def put_down(held: str, away: str | None) -> list[dict[str, Any]]:
    """Put what is held on the table, clear of ``away`` and of what the rest of the plan needs."""
    params: dict[str, Any] = {"target": TABLE, **({"away_from": away} if away else {})}
    return [{"action": "PLACE_ON", "params": params},
            {"action": "OPEN_GRIPPER", "params": {}},
            {"action": "RETREAT_Z", "params": {}}]


def pick(label: str, stale: bool) -> list[dict[str, Any]]:
    """Pick ``label`` up from where the world saw it (a search first when that look is stale)."""
    look = [{"action": "SCAN_AREA", "params": {"target": label}}] if stale else []
    return [{"action": "OPEN_GRIPPER", "params": {}}, *look,
            {"action": "APPROACH_OBJECT", "params": {"target": label}},
            {"action": "DESCEND_TO_GRASP", "params": {"target": label}},
            {"action": "CLOSE_GRIPPER", "params": {"expect_object": "yes"}},
            {"action": "RETREAT_Z", "params": {}}]
