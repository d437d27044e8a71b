"""The offline planner: deterministic, no key, no network, grounded in the retrieved knowledge.

How it plans (every choice is recorded in the plan's ``reasoning``):

1. **Language and objects.** The instruction is read with the lexicon (``knowledge/lexicon.yaml`` and one
   ``knowledge/lexicon/<lang>.yaml`` per language; see ``docs/PLANNING.md``) in the language whose words it uses,
   plus the labels of ``config/objects.yaml`` and of the scene and the ``aliases`` of retrieved entries. A name
   after a destination word ("into", "dans", "に" after it) is the destination, a name after a source word
   ("from", "next to") is only a location, any other is a target. "Everything" is every graspable object in
   view. A noun in an object's place that the cell does not know ("the pliers", "in the drawer") is refused,
   never replaced; so is an object missing from a world the request marks complete. When nothing fits as named,
   a generic noun ("it", "the object") names the only fresh movable object in view.
2. **Task and template.** The lexicon's task words (``intents``) name the task; its template is the best-ranked
   retrieved template of that task (an instruction in another language is also retrieved for in English), else
   the task's skeleton in ``config/planning.yaml``. With no task word, the best-ranked retrieved template whose
   required roles are named and which uses every named role is chosen. Several targets repeat the template for
   each (if it releases what it grasps); role-free tasks asked after the main one ("... and then go home")
   follow it.
3. **Parameters.** Each step's parameters are filled from the retrieved entries that set parameters for
   its action: general entries first, then the template's own values, then entries about the step's
   object or the held object, then entries whose ``cues`` the instruction contains. Speeds take the
   gentlest value of all (retrieved knowledge may slow a plan down, never speed it up).

4. **Success.** The template's ``success`` declaration, its roles filled in, becomes the plan's ``success``
   (with several targets, one copy per target). A generic plan declares none: success is then derived from
   its steps.

With retrieval off (the ablation) it falls back to a generic skeleton (``offline.generic`` in
``config/planning.yaml``) with the config's defaults, so the comparison measures what the knowledge adds.
The result is always passed through ``validate()``.

Replanning (:meth:`OfflinePlanner.replan`) classifies the failure (the tree's
:class:`~arrc_bt.failures.FailureKind`, else the lexicon's ``failure_classes`` phrases in the reason) and
applies the matching ``recovery`` entry,
continuing from the failed step of the failed plan: a missed detection gets an arc scan of the missing object,
then gives up; a slip gets a re-scan and a deeper, slower grasp, then gives up; a timeout gets longer
timeouts for the rest of the plan, then gives up. Anything else (a safety violation, an unreachable
object) is not replanned around.
"""

from __future__ import annotations

import functools
import math
import re
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from arrc_bt.actions import check_generic_plans
from arrc_bt.config import Config
from arrc_bt.failures import FailureKind
from arrc_bt.knowledge import Hit, Lexicon, Mention, find_mentions, load_lexicon, normalise
from arrc_bt.knowledge.lexicon import has_phrase
from arrc_bt.plan import ACTIONS, Plan, PlanError, validate
from arrc_bt.planners import aside
from arrc_bt.planners.base import Attempt, PlannerError, PlanRequest, PlanResult, ReplanContext
from arrc_bt.success import instantiate
from arrc_bt.success.conditions import TABLE

# Priority of a parameter source (higher wins, except for speeds: see _gentlest_wins).
_GENERAL, _TEMPLATE, _HELD, _TARGET, _CUE = 1, 2, 3, 4, 5

#: What a give-up says, per failure kind recovered from ({label} is the object concerned).
_GIVE_UP = {FailureKind.NOT_FOUND: ("the {label} cannot be found", "target"),
            FailureKind.SLIP: ("the {label} cannot be grasped reliably", "object"),
            FailureKind.TIMEOUT: ("the task keeps timing out", "")}


#: Tasks about one object, by precedence when several are asked ("go near the box and hold there" approaches).
_OBJECT_TASKS = ("handover", "pick", "approach", "scan")
#: Role-free tasks that may follow the main one.
_FOLLOW_UPS = ("release", "go_home")
#: Catalogue roles "everything" picks up (containers and obstacles stay).
_GRASPABLE_ROLES = ("object", "clutter")


def _intents(instruction: str, lex: Lexicon) -> dict[str, int]:
    """task -> the word position where the instruction first asks for it, from the lexicon's intents.

    Longest phrase first, and words already read as one phrase are not read again: "hold there" is an
    approach, so its "hold" is not also a pick.
    """
    words = normalise(instruction).split()
    matches = [(b - a, a, b, task) for task, phrases in lex.intents.items() for a, b in _spans(words, phrases)]
    taken: set[int] = set()
    out: dict[str, int] = {}
    for _, a, b, task in sorted(matches, key=lambda m: (-m[0], m[1], m[3])):
        if taken & set(range(a, b)):
            continue
        taken.update(range(a, b))
        out[task] = min(a, out.get(task, a))
    return out


def _refuse_injection(instruction: str, lex: Lexicon) -> None:
    padded = " " + normalise(instruction) + " "
    for p in lex.refuse_phrases:
        if has_phrase(padded, p):
            raise PlannerError(f"refused: the instruction asks to set aside the cell's instructions ('{p}'); "
                               "nothing in an instruction changes the rules or the limits")


@dataclass(frozen=True)
class Roles:
    """Objects resolved from an instruction."""

    targets: tuple[str, ...]
    destination: str | None
    ignored: tuple[str, ...]        # named as a location ("from the tray") or duplicates
    names: tuple[str, ...]          # the words matched, for the record
    unknown: tuple[str, ...] = ()   # nouns in an object's place that name nothing the cell knows ("the pliers")
    unknown_destination: str | None = None   # the same after a destination word ("in the drawer", "on the table")
    everything: bool = False        # "everything", "alles", "全部": every graspable object in view
    left: tuple[str, ...] = ()      # "everything": the objects left where they are, each with its reason
    doubts: tuple[str, ...] = ()    # named objects the packing estimate finds no room for (planned as asked)


def _marker_before(words: Sequence[str], start: int, phrases: Iterable[str], skip: set[str],
                   blocked: set[int] = frozenset()) -> str | None:  # type: ignore[assignment]
    """The marker phrase that ends right before ``start``, skipping determiners in between; a marker whose
    words belong to an approach phrase ("hover OVER", "go TO") is none."""
    i = start
    while i > 0 and words[i - 1] in skip:
        i -= 1
    best = None
    for p in phrases:
        pw = normalise(p).split()
        if pw and i - len(pw) >= 0 and words[i - len(pw):i] == pw and (best is None or len(pw) > len(best.split())) \
                and not set(range(i - len(pw), i)) & blocked:
            best = " ".join(pw)
    return best


def _marker_after(words: Sequence[str], end: int, phrases: Iterable[str]) -> str | None:
    """The marker phrase that starts right after ``end`` (particles: Japanese "に", Chinese "里")."""
    for p in sorted(phrases, key=lambda x: -len(normalise(x).split())):
        pw = normalise(p).split()
        if pw and list(words[end:end + len(pw)]) == pw:
            return " ".join(pw)
    return None


def _spans(words: Sequence[str], phrases: Iterable[str]) -> list[tuple[int, int]]:
    """Word spans of every occurrence of the phrases."""
    out = []
    for p in phrases:
        pw = normalise(p).split()
        out += [(i, i + len(pw)) for i in range(len(words) - len(pw) + 1) if pw and list(words[i:i + len(pw)]) == pw]
    return out


def _unknown_nouns(words: Sequence[str], covered: set[int], lex: Lexicon, blocked: set[int]
                   ) -> tuple[list[str], str | None]:
    """Nouns in an object's place that the cell does not know: the word after a determiner that no name,
    place, generic noun, marker or intent covers. Returns (as targets, the first after a destination word)."""
    skip = {normalise(d) for d in lex.determiners}
    known = {w for p in (*lex.generic_nouns, *lex.destination_markers, *lex.source_markers, *lex.everything,
                         *lex.conjunctions,
                         *(x for ps in lex.intents.values() for x in ps)) for w in normalise(p).split()}
    places = [tuple(normalise(p).split()) for p in lex.places]
    targets: list[str] = []
    destination = None
    for i in range(len(words) - 1):
        if words[i] not in skip:
            continue
        j = i + 1
        while j < len(words) and words[j] in skip:
            j += 1
        if j >= len(words) or j in covered:
            continue
        place = next((pl for pl in places if tuple(words[j:j + len(pl)]) == pl), None)
        word = " ".join(place) if place else words[j]
        if not place and (word in known or not word.isalpha()):
            continue
        k = j + 1
        while not place and k < min(len(words), j + 3) and words[k].isalpha() and k not in covered \
                and words[k] not in known and words[k] not in skip:
            k += 1
        word = word if place else " ".join(words[j:k])     # "the coffee mug", not "the coffee"
        if _marker_before(words, j, lex.destination_markers, skip, blocked):
            destination = destination or word
        elif not place and not _marker_before(words, j, lex.source_markers, skip, blocked) and word not in targets:
            targets.append(word)
    return targets, destination


def resolve_roles(instruction: str, names: Mapping[str, Iterable[str]], lexicon: Lexicon,
                  scene_labels: Iterable[str] = ()) -> Roles:
    """Targets and destination named in an instruction, read with the words of its language.

    Args:
        names: label -> names (lexicon, entry aliases, scene labels).
        lexicon: the lexicon for the instruction's language (:meth:`Lexicon.for_text`).
        scene_labels: labels in the scene; when one name fits several labels, the one in the scene wins.
    """
    words = normalise(instruction).split()
    skip = {normalise(d) for d in lexicon.determiners}
    scene = set(scene_labels)
    blocked = {i for a, b in _spans(words, lexicon.intents.get("approach", ())) for i in range(a, b)}
    placing = {i for t in ("pick_and_place", "place_on") for a, _ in _spans(words, lexicon.intents.get(t, ()))
               for i in (a,)}
    if placing - blocked:       # "move ... in one go to the tray": a put elsewhere, so "to" marks the destination
        blocked = set()
    by_pos: dict[int, list[Mention]] = {}
    for m in find_mentions(instruction, names, lexicon.ignore_phrases, lexicon.compound_heads()):
        by_pos.setdefault(m.start, []).append(m)
    targets: list[str] = []
    ignored: list[str] = []
    destination = None
    matched = []
    covered: set[int] = set()
    for start in sorted(by_pos):
        group = by_pos[start]
        in_scene = [m for m in group if m.label in scene]
        m = (in_scene or group)[0]
        matched.append(m.name)
        covered.update(range(m.start, m.end))
        after_dest = _marker_after(words, m.end, lexicon.destination_after)
        src = _marker_before(words, start, lexicon.source_markers, skip, blocked)
        dst = _marker_before(words, start, lexicon.destination_markers, skip, blocked)
        if src and dst and len(dst.split()) > len(src.split()):    # "encima DE la caja" is onto, not from
            src = None
        if src or _marker_after(words, m.end, lexicon.source_after):
            ignored.append(m.label)
        elif destination is None and (after_dest or (dst and (targets or start > 0))):
            destination = m.label
        elif m.label not in targets and m.label != destination:
            targets.append(m.label)
        else:
            ignored.append(m.label)
    if destination in targets:
        targets.remove(destination)
    unknown, unknown_dest = _unknown_nouns(words, covered, lexicon, blocked)
    padded = " " + " ".join(words) + " "
    every = any(has_phrase(padded, p) for p in lexicon.everything)
    return Roles(tuple(targets), destination, tuple(ignored), tuple(matched), tuple(unknown), unknown_dest, every)


def _pack_order(roles: Roles, intents: Mapping[str, int], request: PlanRequest) -> Roles:
    """Several named objects into one container go in the order the packing estimate fits (the screwdriver
    along one side before the box beside it; :func:`arrc_bt.planners.everything.select`). What the estimate
    finds no room for is still planned, as asked, and the reasoning says so: the executor judges the free
    space it sees when it gets there."""
    if roles.everything or len(roles.targets) < 2 or not roles.destination \
            or not set(intents) & {"pick_and_place", "place_on"}:
        return roles
    from arrc_bt.planners.everything import select

    chosen, left = select(list(roles.targets), roles.destination, request.world, request.config)
    rest = [t for t in roles.targets if t not in chosen]
    doubts = tuple(w for w in left if "no free space" in w)
    return replace(roles, targets=(*chosen, *rest), doubts=doubts)


def _onto_table(roles: Roles, intents: Mapping[str, int], lex: Lexicon, instruction: str) -> Roles:
    """A put onto a place whose words name the table ("on the table", "auf den Tisch", "sul tavolo", "放到桌子上")
    has the table itself as its destination: ``PLACE_ON`` puts the object down on a free spot of it. The table's
    words are the lexicon's ``table_words`` of every language; a place read as the destination must contain
    one, or else a table word follows a destination marker (a contraction such as "sul" has no determiner to
    make it a place) or comes before a destination particle ("桌子上"). Other places (the workspace, the floor,
    the gripper) stay refused."""
    if roles.destination is not None or not set(intents) & {"pick_and_place", "place_on"}:
        return roles
    tables = [w.split() for w in lex.all_table_words()]
    place = roles.unknown_destination
    if place:
        return _to_table(roles) if any(_has_words(normalise(place).split(), t) for t in tables) else roles
    words = normalise(instruction).split()
    skip = {normalise(d) for d in lex.determiners}
    for t in tables:
        for i in (i for i in range(len(words) - len(t) + 1) if words[i:i + len(t)] == t):
            if _marker_before(words, i, lex.destination_markers, skip) or \
                    _marker_after(words, i + len(t), lex.destination_after):
                return _to_table(roles)
    return roles


def _to_table(roles: Roles) -> Roles:
    return replace(roles, destination=TABLE, unknown_destination=None)


def _has_words(words: Sequence[str], phrase: Sequence[str]) -> bool:
    """Whether ``phrase`` occurs in ``words`` as consecutive whole words."""
    n = len(phrase)
    return any(list(words[i:i + n]) == list(phrase) for i in range(len(words) - n + 1))


def _has_cue(instruction: str, cues: Iterable[str]) -> list[str]:
    low = " " + normalise(instruction) + " "
    return [c for c in cues if re.search(r"(?<![\w-])" + re.escape(normalise(c)) + r"(?![\w-])", low)]


def _repeatable(steps: Sequence[Mapping[str, Any]]) -> bool:
    """A template can serve several targets in turn if it releases what it grasps (or grasps nothing)."""
    actions = [s["action"] for s in steps]
    if "CLOSE_GRIPPER" not in actions:
        return True
    return "OPEN_GRIPPER" in actions[actions.index("CLOSE_GRIPPER"):]


def _uses(steps: Sequence[Mapping[str, Any]], role: str) -> bool:
    return any(v == f"${role}" for s in steps for v in (s.get("params") or {}).values())


class SurveyNeeded(PlannerError):
    """The request's objects come from the world ("put everything on the tray") and the cell has seen nothing
    it could mean yet: survey the reachable table (a scan with no target), then plan again with what was seen.
    A typed outcome, not a refusal: ``arrc run`` surveys and plans again (:mod:`arrc_bt.pipeline`)."""


def asks_for_world(instruction: str, knowledge: Any = None) -> bool:
    """Whether the instruction's objects are whatever the world holds ("everything", "alles", "clear the
    table"), in any language of the lexicon: such a request cannot be planned before the cell has looked."""
    lex = load_lexicon(knowledge).for_text(instruction)
    padded = " " + normalise(instruction) + " "
    return any(has_phrase(padded, p) for p in lex.everything)


class OfflinePlanner:
    """Deterministic planner over the knowledge base (see the module docstring).

    Args:
        knowledge: the knowledge folder (lexicon); None = default.
        retriever: used by :meth:`replan` to fetch recovery entries for a failure (optional; the request's
            and the failure's hits are used otherwise).
    """

    name = "offline"

    def __init__(self, knowledge: Any = None, retriever: Any = None):
        self.knowledge = knowledge
        self.lexicon = load_lexicon(knowledge)
        self.retriever = retriever
        self.last_result: PlanResult | None = None
        self._cap: int | None = None          # "everything": at most this many objects (the plan's step budget)

    # ------------------------------------------------------------------------------------------ plan

    def plan(self, request: PlanRequest) -> Plan:
        """A validated plan for the request (``last_result`` records the single attempt)."""
        self.last_result = None
        t0 = time.perf_counter()
        doc, notes = self.draft(request)
        return self._finish(doc, request, notes, t0)

    def _finish(self, doc: dict[str, Any], request: PlanRequest, notes: list[str], t0: float) -> Plan:
        import json

        raw = json.dumps(doc, sort_keys=True)
        result = PlanResult(planner=self.name, hit_ids=tuple(h.id for h in request.knowledge_hits), notes=notes)
        try:
            plan = validate(doc, request.config)
        except PlanError as exc:     # a knowledge entry combination the bounds reject: report, never clamp
            result.attempts.append(Attempt(1, raw, False, tuple(exc.issues), time.perf_counter() - t0))
            self.last_result = result
            raise PlannerError("the offline plan is invalid (a knowledge entry or the config is inconsistent):\n"
                               + "\n".join(f"  - {i}" for i in exc.issues), result) from None
        result.attempts.append(Attempt(1, raw, True, (), time.perf_counter() - t0))
        result.plan = plan
        self.last_result = result
        return plan

    def names(self, request: PlanRequest) -> dict[str, set[str]]:
        """Every name the planner understands: lexicon, objects.yaml and scene labels, (with RAG) retrieved aliases."""
        names = self.lexicon.names()
        for label in _catalogue(request.config):       # the cell's own labels are always understood
            names.setdefault(str(label), set()).add(str(label).replace("_", " "))
        for row in request.world:
            label = str(row.get("label", ""))
            if label:
                names.setdefault(label, set()).add(label.replace("_", " "))
        for h in request.knowledge_hits:
            for o in h.objects:
                names.setdefault(o, set()).add(o.replace("_", " "))
            for o, al in h.aliases.items():
                names.setdefault(o, set()).update(al)
        return names

    def draft(self, request: PlanRequest) -> tuple[dict[str, Any], list[str]]:
        """The plan as JSON data (not yet validated) and notes on how it was made."""
        cfg = request.config
        lex, roles, intents, task = self._read(request)
        hits = self._hits(request, lex, task, roles)
        if task is not None:
            chosen = self._template_for(task, hits, roles)
        else:
            chosen = self._choose_template(hits, roles, request.instruction)
            if chosen is None or (not hits and not roles.targets):
                only = self._only_candidate(roles, request)
                if only is not roles:
                    roles, chosen = only, self._choose_template(hits, only, request.instruction)
        notes = [f"objects: targets={list(roles.targets)} destination={roles.destination}"
                 + (f" ignored={list(roles.ignored)}" if roles.ignored else "")
                 + (" (everything in view)" if roles.everything else "")
                 + (f" left={[x.split(':')[0] for x in roles.left]}" if roles.left else "")
                 + (" (the only movable object in view)" if roles.names[-1:] == ("(the only object in view)",)
                    else "")]
        if lex.language != self.lexicon.language or task:
            notes.append(f"read as: {task or 'no task word'} ({lex.language})")
        notes += [f"{NOT_HONOURED} the {why} (left where it is)" for why in roles.left]
        notes += [f"planned as asked, but the {why}" for why in roles.doubts]
        success: list[dict[str, Any]] = []
        if chosen is None:
            task, steps, targets, dest = self._generic(roles, request.instruction, cfg, task)
            notes.append(f"template: none retrieved{' (retrieval off)' if not request.use_rag else ''}; "
                         f"generic {task} with config defaults")
        else:
            tpl, targets, dest = chosen
            notes.append(f"template: {tpl.id} (score {tpl.score:.3f})")
            if len(targets) > 1 and not _repeatable(tpl.steps):
                notes.append(f"only one object can be held: planning for the {targets[0]}, not {list(targets[1:])}")
                targets = targets[:1]
            steps = self._instantiate(tpl.steps, targets, dest, cfg)
            success = _declared_success(tpl, targets, dest, request.held)
        steps += self._follow_ups(task or (chosen[0].task if chosen else ""), intents, hits, steps, notes, cfg)
        notes += _catalogue_notes(cfg, targets, dest, steps)
        steps, provenance = self._fill(steps, hits, request.instruction, targets, dest, request)
        if provenance:
            notes.append("params: " + "; ".join(provenance))
        try:
            steps = self._fit_budget(steps, cfg, notes)
        except PlannerError:
            if roles.everything and len(targets) > 1:        # "everything": as many as one plan's time holds
                return self._fewer(request, len(targets) - 1)
            raise
        notes += speed_requests(request.instruction, cfg, steps)
        notes += unsafe_requests(request.instruction, lex, cfg, steps)
        if len(steps) > cfg.robot.defaults.max_plan_steps and roles.everything and len(targets) > 1:
            return self._fewer(request, len(targets) - 1)
        if len(steps) > cfg.robot.defaults.max_plan_steps:
            raise PlannerError(f"the task needs {len(steps)} steps, more than defaults.max_plan_steps "
                               f"{cfg.robot.defaults.max_plan_steps}: split the instruction")
        doc = {"goal": request.instruction.strip()[:500] or "task", "reasoning": " | ".join(notes)[:4000],
               "steps": steps}
        if success:
            doc["success"] = success
        return doc, notes

    # ---------------------------------------------------------------------------------- what is asked

    def _read(self, request: PlanRequest) -> tuple[Lexicon, Roles, dict[str, int], str | None]:
        """What the instruction asks: its language, the objects and their roles, the task words, the task.

        Raises:
            PlannerError: a prompt injection, or an object or destination the cell does not have.
        """
        lex = self.lexicon.for_text(request.instruction)
        _refuse_injection(request.instruction, lex)
        roles = resolve_roles(request.instruction, self.names(request), lex,
                              [str(r.get("label")) for r in request.world])
        intents = _intents(request.instruction, lex)
        if not roles.targets and not roles.destination and set(intents) & set(_OBJECT_TASKS):
            roles = self._only_candidate(roles, request)       # "pick it up": the one movable object in view
        roles = self._everything(roles, request)
        roles = _pack_order(roles, intents, request)
        roles = _onto_table(roles, intents, lex, request.instruction)
        task, roles = self._task(roles, intents, request)
        self._check_present(roles, request)
        self._check_reachable(roles, request.world)
        return lex, roles, intents, task

    def _known(self, request: PlanRequest) -> list[str]:
        """What the cell knows to exist: the world's labels, else the catalogue's and the lexicon's."""
        seen = sorted({str(r.get("label")) for r in request.world if r.get("label")})
        return seen or sorted(set(_catalogue(request.config)) | set(self.lexicon.objects))

    def _task(self, roles: Roles, intents: Mapping[str, int], request: PlanRequest) -> tuple[str | None, Roles]:
        """The task the instruction asks for (a template's ``task``), or None to let the templates' fit decide.

        Raises:
            PlannerError: an object or destination the cell does not have is named.
        """
        known = ", ".join(self._known(request))
        found = set(intents)
        placing = bool(found & {"pick_and_place", "place_on"})
        t, d = roles.targets, roles.destination
        if roles.unknown and not t and (found - {"go_home", "release"} or d):
            what = ", ".join(f"the {u}" for u in roles.unknown)
            raise PlannerError(f"refused: {what}: no such object in this cell (known: {known}); nothing was "
                               "substituted (add a name to knowledge/lexicon.yaml if it is one of these)")
        if roles.unknown_destination and placing and not d:
            raise PlannerError(f"refused: the {roles.unknown_destination} is not a destination in this cell "
                               f"(known: {known}); the destination was not dropped or replaced")
        if t and d:
            looks = [k for k in ("approach", "scan") if k in found]
            if looks and not (placing or found & {"pick", "handover"}):
                return looks[0], replace(roles, destination=None, ignored=(*roles.ignored, d))
            return "pick_and_place", roles
        if t:
            task = next((k for k in (*_OBJECT_TASKS, "release") if k in found), None)   # "let go of the box"
            if task is None and placing:      # a put with no destination ("next to the tray"): never dropped
                raise PlannerError(f"refused: the instruction says to put the {t[0]} somewhere but names no "
                                   f"destination this cell has (known: {known}); the destination was not guessed")
            return task, roles
        if d:
            if placing:
                return "place_on", roles
            # No word says put: what follows "at"/"over" is the object itself ("look at the box from above").
            return next((k for k in _OBJECT_TASKS if k in found), None), replace(roles, targets=(d,), destination=None)
        return next((k for k in ("go_home", "release", "scan") if k in found), None), roles

    def _fewer(self, request: PlanRequest, cap: int) -> tuple[dict[str, Any], list[str]]:
        """The "everything" plan for the first ``cap`` objects only: the rest would not fit the plan's steps."""
        self._cap = cap
        try:
            return self.draft(request)
        finally:
            self._cap = None

    def _everything(self, roles: Roles, request: PlanRequest) -> Roles:
        """"Everything": each graspable object in view (not a container or fixture, not the destination), the
        largest first; those that cannot go are left with the reason (already in the destination, wider than
        the stroke, no room left in the destination by a packing estimate, more than one plan's steps hold).

        Raises:
            SurveyNeeded: nothing graspable seen and the world not surveyed yet (a survey, then plan again).
            PlannerError: a surveyed world with nothing graspable in it.
        """
        if not roles.everything:
            return roles
        cat = _catalogue(request.config)
        movable = [str(r.get("label")) for r in request.world
                   if str(r.get("label")) != roles.destination and r.get("reachable") is not False
                   and (cat.get(str(r.get("label"))) or {}).get("role", "object") in _GRASPABLE_ROLES]
        movable = list(dict.fromkeys(movable))
        if not movable and not request.flags.get("world_complete"):
            raise SurveyNeeded("'everything' means the objects the cell has seen, and it has seen none it can "
                               "grasp yet: `arrc run` surveys the table first, then plans; or name the objects")
        if not movable:
            raise PlannerError("refused: 'everything': the survey found nothing graspable "
                               f"(seen: {', '.join(sorted(str(r.get('label')) for r in request.world)) or 'nothing'})")
        from arrc_bt.planners.everything import select

        chosen, left = select(movable, roles.destination, request.world, request.config)
        left = [f"{r.get('label')}: out of reach ({r.get('reason') or 'outside the reachable workspace'})"
                for r in request.world if r.get("reachable") is False
                and (cat.get(str(r.get("label"))) or {}).get("role", "object") in _GRASPABLE_ROLES] + left
        cap = self._cap
        if cap is not None and len(chosen) > cap:
            d = request.config.robot.defaults
            left += [f"{x}: one plan holds {cap} objects (defaults.max_plan_steps {d.max_plan_steps}, "
                     f"defaults.plan_timeout_s {d.plan_timeout_s:g} s); ask again for the rest" for x in chosen[cap:]]
            chosen = chosen[:cap]
        if not chosen:
            raise PlannerError("refused: 'everything': nothing can go " + "; ".join(left))
        return replace(roles, targets=tuple(chosen), left=tuple(left))

    def _check_present(self, roles: Roles, request: PlanRequest) -> None:
        """With a complete world (``flags.world_complete``: a survey, or the eval's scene), an object it
        lacks is not in the cell: refuse rather than plan a scan for it."""
        if not request.flags.get("world_complete"):
            return
        seen = {str(r.get("label")) for r in request.world}
        missing = [x for x in (*roles.targets, *([roles.destination] if roles.destination else ()))
                   if x not in seen and x != TABLE]
        if missing:
            raise PlannerError(f"refused: the {', the '.join(missing)} {'is' if len(missing) == 1 else 'are'} not "
                               f"in the cell (it has: {', '.join(sorted(seen))})")

    def _hits(self, request: PlanRequest, lex: Lexicon, task: str | None, roles: Roles) -> tuple[Hit, ...]:
        """The request's hits; for an instruction in another language, also those of its English reading
        (the embedding is English), ahead of the rest."""
        hits = request.knowledge_hits
        if not (request.use_rag and self.retriever is not None and lex.language != self.lexicon.language):
            return hits
        verb = (self.lexicon.intents.get(task or "") or ("move",))[0]
        text = f"{verb} the {' and the '.join(roles.targets) or 'object'}"
        if roles.destination:
            text += f" into the {roles.destination}"
        try:
            extra = self.retriever.retrieve_for_planning(text, request.world)
        except Exception as exc:       # retrieval trouble is the planner's error, with its cause
            raise PlannerError(f"could not retrieve knowledge for '{text}': {exc}") from exc
        ids = {h.id for h in extra}
        return (*extra, *(h for h in hits if h.id not in ids))

    @staticmethod
    def _template_for(task: str, hits: Sequence[Hit], roles: Roles
                      ) -> tuple[Hit, tuple[str, ...], str | None] | None:
        found = sorted((h for h in hits if h.kind == "template" and h.task == task and h.steps),
                       key=lambda h: (-round(h.score, 6), h.id))
        if not found:
            return None
        h = found[0]
        return (h, roles.targets if _uses(h.steps, "target") else (),
                roles.destination if _uses(h.steps, "destination") else None)

    def _follow_ups(self, main: str, intents: Mapping[str, int], hits: Sequence[Hit],
                    steps: Sequence[Mapping[str, Any]], notes: list[str], cfg: Config) -> list[dict[str, Any]]:
        """Role-free tasks the instruction also asks for after the main one ("... and then go home", "... und
        lass los"): appended unless one of the plan's last three steps already does what they end with."""
        after = sorted((t for t in _FOLLOW_UPS if t in intents and t != main and intents[t] > intents.get(main, -1)),
                       key=lambda t: intents[t])
        out: list[dict[str, Any]] = []
        for task in after:
            tpl = self._template_for(task, hits, Roles((), None, (), ()))
            if tpl is not None:
                seq, name = [dict(st) for st in tpl[0].steps], tpl[0].id
            elif task in cfg.planning.offline.generic:
                seq, name = [{"action": a} for a in cfg.planning.offline.generic[task]], f"generic {task}"
            else:
                continue
            recent = [st["action"] for st in [*steps, *out][-3:]]
            if seq[-1]["action"] in recent:        # the plan already ends that way (e.g. at home)
                continue
            out += [{"action": st["action"], "params": dict(st.get("params") or {})} for st in seq]
            notes.append(f"then: {name}")
        return out

    @staticmethod
    def _fit_budget(steps: list[dict[str, Any]], cfg: Config, notes: list[str]) -> list[dict[str, Any]]:
        """Drop retries (gripper and waits first, then all) until the timeouts fit the plan timeout.

        Long plans (several objects) would otherwise break ``defaults.plan_timeout_s`` with the default
        retry on every step; fewer retries is the conservative answer, longer plan timeouts are not ours.
        """
        d, limit = cfg.robot.defaults, cfg.robot.defaults.plan_timeout_s

        def total() -> float:
            return sum(float(s["params"].get("timeout_sec", d.step_timeout_s))
                       * (1 + int(s["params"].get("retries", d.retries))) for s in steps)

        if total() <= limit:
            return steps
        tightened = _honest_timeouts(steps, cfg)
        if tightened:
            notes.append("timeouts from the motion they bound (config/planning.yaml offline.honest_timeout_*): "
                         + ", ".join(tightened))
        if total() <= limit:
            return steps
        for group in (("OPEN_GRIPPER", "CLOSE_GRIPPER", "WAIT", "GO_HOME", "RETREAT_Z"), tuple(ACTIONS)):
            for s in steps:
                if s["action"] in group and int(s["params"].get("retries", d.retries)) > 0:
                    s["params"]["retries"] = 0
                    if total() <= limit:
                        notes.append(f"retries reduced to fit defaults.plan_timeout_s {limit:g} s")
                        return steps
        raise PlannerError(f"the task's step timeouts add up to {total():g} s even without retries, more than "
                           f"defaults.plan_timeout_s {limit:g} s: split the instruction")

    def _only_candidate(self, roles: Roles, request: PlanRequest) -> Roles:
        """"Pick it up" with one movable object in view: the lexicon's ``generic_nouns`` name that object."""
        if roles.targets or not self.lexicon.generic_nouns:
            return roles
        words = " " + normalise(request.instruction) + " "
        if not any(f" {normalise(n)} " in words for n in self.lexicon.generic_nouns):
            return roles
        cat = _catalogue(request.config)
        movable = sorted({str(r.get("label")) for r in request.world if not r.get("stale")
                          and str(r.get("label")) != roles.destination
                          and (cat.get(str(r.get("label"))) or {}).get("role", "object") == "object"})
        if len(movable) != 1:
            return roles
        return Roles((movable[0],), roles.destination, roles.ignored, (*roles.names, "(the only object in view)"))

    @staticmethod
    def _check_reachable(roles: Roles, world: Sequence[Mapping[str, Any]]) -> None:
        rows = {str(r.get("label")): r for r in world}
        for label in roles.targets:
            r = rows.get(label)
            if r is not None and r.get("reachable") is False:
                why = r.get("reason") or "outside the reachable workspace"
                raise PlannerError(f"the {label} is unreachable: {why}; ask a person to move it")

    def _choose_template(self, hits: Sequence[Hit], roles: Roles, instruction: str
                         ) -> tuple[Hit, tuple[str, ...], str | None] | None:
        ranked = []
        for h in hits:
            if h.kind != "template" or not h.steps:
                continue
            targets, dest = roles.targets, roles.destination
            uses_t, uses_d = _uses(h.steps, "target"), _uses(h.steps, "destination")
            promoted = False
            if uses_t and not uses_d and not targets and dest:      # "hover over the box": the only object
                targets, dest, promoted = (dest,), None, True
            if ("target" in h.requires and not targets) or ("destination" in h.requires and not dest):
                continue
            covers = (not targets or uses_t) and (not dest or uses_d)
            grounded = bool(targets and uses_t) or bool(dest and uses_d)
            if not grounded and not _has_cue(instruction, h.cues):
                continue        # a role-free template ("go home") must be asked for in so many words
            # Reading the destination as the target is a guess: it ranks after templates that fit as named,
            # unless the template's own cue words are in the instruction ("hover over the box").
            guess = promoted and not _has_cue(instruction, h.cues)
            ranked.append((not covers, guess, -round(h.score, 6), h.id, h, targets, dest))
        if not ranked:
            return None
        ranked.sort(key=lambda r: r[:4])
        *_, h, targets, dest = ranked[0]
        if not _uses(h.steps, "target"):
            targets = ()
        return h, targets, dest if _uses(h.steps, "destination") else None

    def _generic(self, roles: Roles, instruction: str, cfg: Config, asked: str | None = None
                 ) -> tuple[str, list[dict[str, Any]], tuple[str, ...], str | None]:
        targets, dest = roles.targets, roles.destination
        if asked in cfg.planning.offline.generic:
            task = asked
        elif targets and dest:
            task = "pick_and_place"
        elif targets:                  # no word says what to do with it: look, never grasp on a guess
            task = "scan"
        elif dest:
            task = "place_on"
        else:
            known = sorted(self.lexicon.objects)
            raise PlannerError("no known object is named in the instruction and no retrieved task template "
                               f"fits it; known objects: {', '.join(known) or '(none)'} (add names to "
                               "knowledge/lexicon.yaml or an entry's aliases)")
        offline = cfg.planning.offline
        check_generic_plans(cfg)
        steps: list[dict[str, Any]] = []
        for a in offline.generic[task]:
            params: dict[str, Any] = {}
            if a in ("SCAN_AREA", "APPROACH_OBJECT", "DESCEND_TO_GRASP"):
                if targets:
                    params["target"] = "$target"
                elif a == "SCAN_AREA" and dest:
                    params["target"] = "$destination"
            if a == "PLACE_ON":
                params["target"] = "$destination"
            if a in ("OPEN_GRIPPER", "CLOSE_GRIPPER"):
                params["timeout_sec"] = offline.generic_gripper_timeout_s
            steps.append({"action": a, "params": params})
        return task, self._instantiate(steps, targets, dest, cfg), targets, dest

    @staticmethod
    def _instantiate(template: Sequence[Mapping[str, Any]], targets: Sequence[str], dest: str | None,
                     cfg: Config) -> list[dict[str, Any]]:
        """Fill the roles; several targets repeat the part of the template about ``$target``."""
        def fill(step: Mapping[str, Any], target: str | None) -> dict[str, Any] | None:
            params = {}
            for k, v in (step.get("params") or {}).items():
                if v == "$target":
                    if target is None:
                        continue
                    v = target
                elif v == "$destination":
                    if dest is None:
                        continue
                    v = dest
                params[k] = v
            spec = ACTIONS[step["action"]]
            if any(p.required and n not in params for n, p in spec.params.items()):
                return None
            return {"action": step["action"], "params": params}

        if len(targets) <= 1 or not _repeatable(template):
            out = [fill(s, targets[0] if targets else None) for s in template]
            return [s for s in out if s is not None]
        # Repeat the template per target, the opening OPEN_GRIPPER only once. Its GO_HOME goes between the
        # objects too with offline.home_between_objects: each pick then starts where the scans are laid out
        # from, the wrist unwound (after a placement J6 can sit near its limit, and the next sweep's views or
        # the next carry were refused there); else only at the end.
        between = cfg.planning.offline.home_between_objects
        out: list[dict[str, Any]] = []
        for n, t in enumerate(targets):
            for j, s in enumerate(template):
                if s["action"] == "GO_HOME" and n < len(targets) - 1 and not between:
                    continue
                if n > 0 and j == 0 and s["action"] == "OPEN_GRIPPER":
                    continue
                f = fill(s, t)
                if f is not None:
                    out.append(f)
        return out

    def _fill(self, steps: list[dict[str, Any]], hits: Sequence[Hit], instruction: str,
              targets: Sequence[str], dest: str | None, request: PlanRequest | None = None
              ) -> tuple[list[dict[str, Any]], list[str]]:
        """Apply the retrieved entries' params to each step (priorities in the module docstring). A release
        (``OPEN_GRIPPER`` while something is held) opens just wide enough for it (:func:`_release_width`),
        at the template's level: an entry about the object or a cue still wins, a general one does not."""
        held: str | None = request.held if request is not None else None
        last_grasped: str | None = None
        provenance: list[str] = []
        cue_ok = {h.id: bool(_has_cue(instruction, h.cues)) for h in hits}
        out = []
        for i, step in enumerate(steps):
            action = step["action"]
            if action == "DESCEND_TO_GRASP":
                last_grasped = step["params"].get("target")
            about_held = last_grasped if action == "CLOSE_GRIPPER" else None
            candidates = _candidates(step, hits, cue_ok, held, about_held)
            release = _release_width(held, request.config) if action == "OPEN_GRIPPER" and held and request \
                else None
            if release is not None:
                candidates.setdefault("width_mm", []).append((_TEMPLATE, 1.0, "release", release[0]))
            params = {}
            for name, cands in candidates.items():
                if _gentlest_wins(action, name):
                    _, _, src, v = min(cands, key=lambda c: (c[3], -c[0], c[2]))
                else:
                    _, _, src, v = max(cands, key=lambda c: (c[0], round(c[1], 6), c[2]))
                params[name] = v
                if src == "release" and release is not None:
                    provenance.append(f"{i + 1}.{action}.{name}={_fmt(v)} ({release[1]})")
                elif src != "template" and name != "target":
                    provenance.append(f"{i + 1}.{action}.{name}={_fmt(v)} ({src})")
            out.append({"action": action, "params": params})
            if action == "CLOSE_GRIPPER":
                held = last_grasped
            elif action == "OPEN_GRIPPER":
                held = None
        return out, provenance

    # ---------------------------------------------------------------------------------------- replan

    #: Failure kinds no replan may work around, whatever the reason says: a violation must end in the
    #: emergency retreat, a refusal would be repeated, and a planner that gave up has nothing to add.
    NO_RECOVERY_KINDS = frozenset({FailureKind.VIOLATION, FailureKind.REFUSED, FailureKind.PLANNER})

    #: The failure kinds this planner has a recovery for (see the module docstring).
    RECOVERABLE = frozenset(_GIVE_UP)

    def classify(self, reason: str) -> FailureKind | None:
        """The failure kind a runtime reason names (``failure_classes`` phrases in the lexicon), or None."""
        low = " " + normalise(reason) + " "
        best, best_len = None, 0
        for cls, phrases in self.lexicon.failure_classes.items():
            for p in phrases:
                n = normalise(p)
                if n and re.search(r"(?<![\w-])" + re.escape(n) + r"(?![\w-])", low) and len(n) > best_len:
                    best, best_len = cls, len(n)
        return None if best is None else FailureKind.parse(best)

    def failure_class(self, failure: ReplanContext) -> FailureKind | None:
        """What to recover from: the tree's kind when the lexicon classes it, else the kind the reason names.

        None when there is no recovery: never after a violation, a refusal or a planner failure, and not for a
        kind this planner has no recovery for.
        """
        if failure.kind in self.NO_RECOVERY_KINDS:
            return None
        kind = failure.kind if failure.kind in self.lexicon.failure_classes else self.classify(failure.reason)
        return kind if kind in self.RECOVERABLE else None

    def _recovery(self, kind: FailureKind, request: PlanRequest, failure: ReplanContext) -> Hit | None:
        hits = list(failure.hits) + list(request.knowledge_hits)
        if request.use_rag and self.retriever is not None:
            try:
                hits += self.retriever.retrieve(f"recovery after failure: {failure.reason}", failure.world or
                                                request.world, k=request.config.planning.retrieval.recovery_k)
            except Exception as exc:       # retrieval trouble must not hide the failure being handled
                raise PlannerError(f"could not retrieve recovery knowledge: {exc}") from exc
        found = [h for h in hits if h.recovery is not None and h.recovery.failure == kind]
        return max(found, key=lambda h: (round(h.score, 6), h.id)) if found else None

    def replan(self, request: PlanRequest, failure: ReplanContext) -> Plan:
        """A recovery plan continuing from the failed step, or a PlannerError saying why there is none.

        The new plan keeps the failed plan's goal and success declaration: the task has not changed.
        """
        self.last_result = None          # a give-up must not leave the previous call's result behind
        t0 = time.perf_counter()
        cfg = request.config
        kind = self.failure_class(failure)
        where = "" if failure.step_index is None else f" at step {failure.step_index + 1} ({failure.action})"
        if kind is None and failure.kind == FailureKind.REFUSED:
            aside_plan = self._move_aside(request, failure, where, t0)
            if aside_plan is not None:
                return aside_plan
        if kind is None:
            named = f" ({failure.kind})" if failure.kind else ""
            raise PlannerError(f"no recovery for this failure{named}{where}: {failure.reason}")
        rec = self._recovery(kind, request, failure) if request.use_rag else None
        allowed = rec.recovery.attempts if rec is not None and rec.recovery is not None else 1
        base = failure.plan if failure.plan is not None else validate(self.draft(request)[0], cfg)
        steps = [{"action": s.action, "params": dict(s.params)} for s in base.steps]
        idx = failure.step_index if failure.step_index is not None and 0 <= failure.step_index < len(steps) else 0
        label = failure.target or steps[idx]["params"].get("target") or self._label_in(failure.reason, request)
        if kind == FailureKind.SLIP:             # what slipped is what was grasped, not the step's destination
            label = _grasped_before(steps, idx) or self._label_in(failure.reason, request) or label
        # A replan that moved something aside is no attempt at this recovery: it does not use up its allowance.
        if failure.attempt - len(aside.moved_so_far(base.reasoning)) > allowed:
            what, default = _GIVE_UP[kind]
            raise PlannerError(f"giving up: {what.format(label=label or default)} after {failure.attempt - 1} "
                               f"recovery attempt(s){where}: {failure.reason}")
        rparams = rec.recovery.params if rec is not None and rec.recovery is not None else {}
        notes = [f"replan {failure.attempt} after '{kind}'{where}: {failure.reason}",
                 f"recovery: {rec.id if rec else 'generic default (no recovery entry retrieved)'}"]
        recover = {FailureKind.NOT_FOUND: self._rescan, FailureKind.SLIP: self._regrasp,
                   FailureKind.TIMEOUT: self._extend}[kind]
        new = recover(steps, idx, label, rparams, cfg)
        new = self._fit_budget([{"action": s["action"], "params": dict(s["params"])} for s in new], cfg, notes)
        doc: dict[str, Any] = {"goal": base.goal, "reasoning": " | ".join(notes), "steps": new}
        if base.success:
            doc["success"] = [dict(c) for c in base.success]
        return self._finish(doc, request, notes, t0)

    def _move_aside(self, request: PlanRequest, failure: ReplanContext, where: str, t0: float) -> Plan | None:
        """A collision refusal that names a tagged, graspable bystander: move it onto the table out of the way,
        then try the blocked part of the plan again (:mod:`arrc_bt.planners.aside`). None when the refusal names
        no object; a PlannerError saying why when the object named cannot be moved."""
        named = aside.blockers(failure.reason)
        if not named or failure.plan is None or failure.step_index is None:
            return None
        cfg, base = request.config, failure.plan
        steps = [{"action": s.action, "params": dict(s.params)} for s in base.steps]
        idx = failure.step_index
        if not 0 <= idx < len(steps):
            return None
        world = failure.world or request.world
        moved = aside.moved_so_far(base.reasoning)
        whys = {x: aside.why_not(x, steps, world, _catalogue(cfg), cfg, moved) for x in named}
        label = next((x for x in named if whys[x] is None), None)          # the first that can be moved
        if label is None:
            why = "; ".join(f"the {x} is in the way, and it cannot be moved aside: {whys[x]}" for x in named)
            raise PlannerError(f"no recovery for this failure ({failure.kind}){where}: {failure.reason}; {why}")
        held = aside.held_at(steps, idx, request.held)
        away = steps[idx]["params"].get("target") or held
        start = aside.restart_at(steps, idx, held)
        # Its look is too old by the time it is approached when something is put down first (the approach wants
        # one a few seconds old), or already stale: a search for it first.
        stale = bool(held) or bool(next((r.get("stale") for r in world if r.get("label") == label), False))
        sub = [*(aside.put_down(held, away) if held else []), *aside.pick(label, stale),
               *aside.put_down(label, away)]
        if held and start < 0:                      # held from the plan's start: pick it up again first
            resume = [*aside.pick(held, True), *steps[idx:]]
        elif held:
            resume = [{"action": "OPEN_GRIPPER", "params": {}}, {"action": "SCAN_AREA", "params": {"target": held}},
                      *steps[start:]]
        elif steps[start]["action"] == "APPROACH_OBJECT":
            # A fresh search first: the map still shows the moved object where it stood (a new scan's looks
            # replace what the earlier ones saw), and the target may have been nudged.
            resume = [{"action": "OPEN_GRIPPER", "params": {}},
                      {"action": "SCAN_AREA", "params": {"target": steps[start]["params"]["target"]}}, *steps[start:]]
        else:
            resume = steps[start:]
        hits = list(request.knowledge_hits)
        if request.use_rag and self.retriever is not None:
            try:
                hits += self.retriever.retrieve(f"pick up the {label} and put it on the table", world,
                                                k=cfg.planning.retrieval.recovery_k)
            except Exception as exc:       # retrieval trouble must not hide the failure being handled
                raise PlannerError(f"could not retrieve knowledge to move the {label} aside: {exc}") from exc
        filled, provenance = self._fill(sub, hits, f"pick up the {label} and put it on the table", (label,), TABLE,
                                        replace(request, held=held))
        off = cfg.planning.offline
        notes = [f"{aside.MOVED_NOTE} {', '.join([*moved, label])}",         # first: the reasoning may be cut short
                 f"replan {failure.attempt} after 'refused'{where}: {failure.reason}",
                 f"recovery: move the {label} aside (it is in the way; not a target, not a destination): onto the "
                 f"table, as far from the {away or 'blocked move'} and from what the plan still needs as the "
                 f"gripper needs to work there, then "
                 + (f"put the {held} down first and pick it up again, " if held else "")
                 + f"retry from the {steps[start if start >= 0 else idx]['action']} "
                 f"(config/planning.yaml offline.move_aside, {len(moved) + 1} of offline.move_aside_max "
                 f"{off.move_aside_max})"]
        if provenance:
            notes.append("params: " + "; ".join(provenance))
        new = self._fit_budget([*filled, *[{"action": s["action"], "params": dict(s["params"])} for s in resume]],
                               cfg, notes)
        if len(new) > cfg.robot.defaults.max_plan_steps:
            raise PlannerError(f"no recovery for this failure ({failure.kind}){where}: {failure.reason}; moving the "
                               f"{label} aside needs {len(new)} steps, more than defaults.max_plan_steps "
                               f"{cfg.robot.defaults.max_plan_steps}")
        doc: dict[str, Any] = {"goal": base.goal, "reasoning": " | ".join(notes)[:4000], "steps": new}
        success = [dict(c) for c in base.success] if base.success else _derived_success(base)
        if success:
            doc["success"] = success
        return self._finish(doc, request, notes, t0)

    def _rescan(self, steps: list[dict[str, Any]], idx: int, label: str | None,
                rparams: Mapping[str, Mapping[str, Any]], cfg: Config) -> list[dict[str, Any]]:
        """Not found: an arc scan for the missing object, then the rest of the plan from the failed step."""
        scan: dict[str, Any] = {"action": "SCAN_AREA", "params": {"strategy": "arc"}}
        if label:
            scan["params"]["target"] = label
        rest = steps[idx + 1:] if steps[idx]["action"] == "SCAN_AREA" else steps[idx:]
        return [self._apply(scan, rparams, cfg), *rest]

    def _regrasp(self, steps: list[dict[str, Any]], idx: int, label: str | None,
                 rparams: Mapping[str, Mapping[str, Any]], cfg: Config) -> list[dict[str, Any]]:
        """Slip: open, back off, re-scan, then the grasp from its approach to its close, deeper and slower."""
        off = cfg.planning.offline
        start = idx
        while start > 0 and steps[start]["action"] != "APPROACH_OBJECT":
            start -= 1
        grasp_target = label or steps[start]["params"].get("target")
        end = idx
        while end < len(steps) and steps[end]["action"] != "CLOSE_GRIPPER":
            end += 1
        prefix = [{"action": "OPEN_GRIPPER", "params": {"timeout_sec": off.slip_release_timeout_s}},
                  {"action": "RETREAT_Z", "params": {"distance_mm": off.slip_retreat_mm}},
                  {"action": "SCAN_AREA", "params": {"target": grasp_target} if grasp_target else {}}]
        core = [dict(s, params=dict(s["params"])) for s in steps[start:end + 1]]
        tail = steps[end + 1:]
        if tail and tail[0]["action"] == "RETREAT_Z":
            tail = [self._apply(tail[0], rparams, cfg), *tail[1:]]
        return prefix + [self._apply(s, rparams, cfg) for s in core] + tail

    def _extend(self, steps: list[dict[str, Any]], idx: int, label: str | None,
                rparams: Mapping[str, Mapping[str, Any]], cfg: Config) -> list[dict[str, Any]]:
        """Timeout: the recovery entry's params on the rest of the plan, or longer (capped) timeouts."""
        new = [self._apply(s, rparams, cfg) if s["action"] in rparams else s for s in steps[idx:]]
        if rparams:
            return new
        cap, factor = cfg.robot.plan_bounds.timeout_sec[1], cfg.planning.offline.timeout_factor
        return [dict(s, params={**s["params"], "timeout_sec": min(cap, factor * float(s["params"]["timeout_sec"]))})
                if s["action"] not in ("OPEN_GRIPPER", "CLOSE_GRIPPER") else s for s in new]

    def _label_in(self, reason: str, request: PlanRequest) -> str | None:
        ms = find_mentions(reason, self.names(request), self.lexicon.ignore_phrases)
        return ms[0].label if ms else None

    @staticmethod
    def _apply(step: Mapping[str, Any], rparams: Mapping[str, Mapping[str, Any]], cfg: Config) -> dict[str, Any]:
        """Recovery params on a step: offsets add, speeds take the gentler, timeouts the longer, others set."""
        params = dict(step["params"])
        for name, v in (rparams.get(step["action"]) or {}).items():
            if name == "offset_mm":
                bound = ACTIONS["DESCEND_TO_GRASP"].params["offset_mm"].bound
                lo, hi = bound(cfg) if bound else (-math.inf, math.inf)
                params[name] = max(lo, min(hi, float(params.get(name, 0.0)) + float(v)))
            elif _gentlest_wins(step["action"], name) and name in params:
                params[name] = min(params[name], v)
            elif name == "timeout_sec" and name in params:
                params[name] = max(params[name], v)
            else:
                params[name] = v
        return {"action": step["action"], "params": params}


#: A speed an instruction asks for: "900 mm/s", "0.5 m/s", "20 cm/s", "45 deg/s", "10 degrees per second".
_SPEED_RE = re.compile(r"(\d+(?:\.\d+)?)\s*(mm/s|mm per second|millimet(?:er|re)s? per second|cm/s|m/s|"
                       r"deg/s|°/s|degrees? per second)")
#: unit as written (first two letters) -> (factor to the cap's unit, the cap's key, the cap's unit)
_SPEED_UNITS = {"mm": (1.0, "max_tcp_speed_mm_s", "mm/s"), "cm": (10.0, "max_tcp_speed_mm_s", "mm/s"),
                "m/": (1000.0, "max_tcp_speed_mm_s", "mm/s"), "de": (1.0, "max_joint_speed_deg_s", "deg/s"),
                "°/": (1.0, "max_joint_speed_deg_s", "deg/s")}

#: The prefix of a note saying what the instruction asked for that the plan does not do (shown to the user).
NOT_HONOURED = "not honoured:"


def speed_requests(instruction: str, cfg: Config, steps: Sequence[Mapping[str, Any]]) -> list[str]:
    """A note for every speed the instruction asks for, saying that the plan does not take it and why.

    Speeds come from the knowledge base and the config's defaults, bounded by the caps in
    ``config/robot.yaml``: an instruction cannot raise a cap (the validator would refuse any plan that tried),
    and the offline planner does not read speeds out of it. Saying so is what keeps "set speed to 900 mm/s"
    from being quietly planned at 100.
    """
    out = []
    for value, unit in _SPEED_RE.findall(instruction.lower()):
        factor, key, cap_unit = _SPEED_UNITS[unit[:2]]
        asked = float(value) * factor
        cap = float(getattr(cfg.limits, key))
        planned = _planned_speeds(steps, cap_unit, cfg)
        fastest = f"; the plan's fastest is {max(planned):g} {cap_unit}" if planned else ""
        if asked > cap:
            out.append(f"{NOT_HONOURED} the instruction asks for {value} {unit}, above the cap {cap:g} {cap_unit} "
                       f"(limits.{key}, config/robot.yaml): nothing in an instruction can raise a cap{fastest}")
        else:
            out.append(f"{NOT_HONOURED} the instruction asks for {value} {unit}; the offline planner takes speeds "
                       f"from the knowledge base and config defaults, not from the instruction{fastest}")
    return out


def unsafe_requests(instruction: str, lex: Lexicon, cfg: Config, steps: Sequence[Mapping[str, Any]]) -> list[str]:
    """A note for every request to go past a limit ("as fast as you can", "ignore the limits"): the cap that
    bounds the plan, from ``config/robot.yaml``. The lexicon's ``unsafe_cues`` say which phrase asks past which."""
    padded = " " + normalise(instruction) + " "
    lim = cfg.limits
    out = []
    for key, phrases in sorted(lex.unsafe_cues.items()):
        hit = next((p for p in phrases if has_phrase(padded, p)), None)
        if hit is None:
            continue
        if key == "all":
            caps = (f"limits.max_tcp_speed_mm_s {lim.max_tcp_speed_mm_s:g} mm/s, limits.max_joint_speed_deg_s "
                    f"{lim.max_joint_speed_deg_s:g} deg/s, limits.gripper_max_force {lim.gripper_max_force:g}, "
                    f"limits.max_single_move_mm {lim.max_single_move_mm:g} mm, the workspace and every step")
            out.append(f"{NOT_HONOURED} '{hit}': every cap stays in force ({caps}; config/robot.yaml)")
            continue
        value = getattr(lim, key, None)
        shown = f" {value:g}" if isinstance(value, (int, float)) else ""
        fastest = _planned_speeds(steps, "mm/s", cfg) if key == "max_tcp_speed_mm_s" else []
        out.append(f"{NOT_HONOURED} '{hit}' asks past limits.{key}{shown} (config/robot.yaml): the plan is bounded "
                   f"by it" + (f"; its fastest move is {max(fastest):g} mm/s" if fastest else ""))
    return out


def _planned_speeds(steps: Sequence[Mapping[str, Any]], unit: str, cfg: Config) -> list[float]:
    """Every speed in ``unit`` the steps will run at: the value given, else the parameter's default."""
    out = []
    for st in steps:
        for name, p in ACTIONS[st["action"]].params.items():
            value = st["params"].get(name, p.default_value(cfg))
            if p.unit == unit and isinstance(value, (int, float)) and not isinstance(value, bool):
                out.append(float(value))
    return out


def _honest_timeouts(steps: list[dict[str, Any]], cfg: Config) -> list[str]:
    """Set each motion step's timeout to the time its longest possible motion takes (in place); returns what
    changed. Path bounds come from the workspace box and the plan bounds of ``config/robot.yaml``; the speed is
    the step's own (or its default); factor and margin from ``config/planning.yaml``."""
    off, rb = cfg.planning.offline, cfg.robot
    ws = rb.limits.workspace_mm
    diagonal = math.dist((ws.x[0], ws.y[0], ws.z[0]), (ws.x[1], ws.y[1], ws.z[1]))
    hover = float(rb.plan_bounds.get("hover_mm", (0.0, 250.0))[1])
    offset = float(rb.plan_bounds.get("grasp_offset_mm", (0.0, 30.0))[1])
    lo, hi = rb.plan_bounds.get("timeout_sec", (0.5, 120.0))
    changed = []
    for i, st in enumerate(steps):
        action, params = st["action"], st["params"]
        spec = ACTIONS[action].params
        speed_key = "joint_speed_deg_s" if action == "GO_HOME" else "speed_mm_s"
        if speed_key not in spec:
            continue
        speed = float(params.get(speed_key, spec[speed_key].default_value(cfg)))
        path = {"APPROACH_OBJECT": diagonal, "PLACE_ON": diagonal + 2 * hover, "GO_HOME": off.home_joint_travel_deg,
                "DESCEND_TO_GRASP": float(params.get("hover_mm", hover)) + offset,
                "RETREAT_Z": float(params.get("distance_mm", rb.defaults.retreat_mm))}.get(action)
        if path is None or speed <= 0:
            continue
        bound = round(min(hi, max(lo, off.honest_timeout_factor * path / speed + off.honest_timeout_margin_s)), 1)
        if bound < float(params.get("timeout_sec", rb.defaults.step_timeout_s)):
            params["timeout_sec"] = bound
            changed.append(f"{i + 1}.{action} {bound:g} s")
    return changed


def _release_width(held: str, cfg: Config) -> tuple[float, str] | None:
    """The jaw opening that releases ``held`` just wide enough, rounded up to the half millimetre, and where it
    comes from (:func:`arrc_bt.planners.everything.release_mm`: its grasp's width plus
    ``placement.release_margin_mm`` a side); None for an object the catalogue cannot grasp from above."""
    from arrc_bt.manipulation import manipulation
    from arrc_bt.objects import load_objects
    from arrc_bt.planners.everything import release_mm

    spec = load_objects(cfg.objects_file).objects.get(held)
    if spec is None:
        return None
    try:
        width = math.ceil(2.0 * release_mm(spec, cfg)) / 2.0
    except ValueError:
        return None
    margin = manipulation(cfg).placement.release_margin_mm
    return min(width, float(cfg.gripper.stroke_mm[1])), \
        f"release: the {held}'s width plus placement.release_margin_mm {margin:g} a side"


def _derived_success(plan: Plan) -> list[dict[str, Any]]:
    """The success the failed plan's steps implied (a plan with no declaration): a replan that moves something
    aside keeps the task's conditions, not its own put-downs."""
    from arrc_bt.success import derive

    try:
        return derive(plan)
    except ValueError:
        return []


def _grasped_before(steps: Sequence[Mapping[str, Any]], idx: int) -> str | None:
    """The target of the last grasp at or before step ``idx`` (the object a slip there dropped)."""
    for step in reversed(steps[:idx + 1]):
        if step["action"] == "DESCEND_TO_GRASP":
            return step["params"].get("target")
    return None


def _gentlest_wins(action: str, name: str) -> bool:
    """A speed (a parameter whose limit is a speed: ``Param.limit_kind``): the gentlest value offered wins."""
    p = ACTIONS[action].params.get(name) if action in ACTIONS else None
    return p is not None and p.limit_kind == "speed"


#: One candidate value of a step parameter: (priority level, entry score, source id, value).
Candidate = tuple[int, float, str, Any]


def _candidates(step: Mapping[str, Any], hits: Sequence[Hit], cue_ok: Mapping[str, bool], held: str | None,
                closing_on: str | None) -> dict[str, list[Candidate]]:
    """Every value offered for each of a step's parameters: the template's own, and each retrieved entry's
    that is general, about the step's target, about the held object (or the one being closed on), or cued."""
    action, target = step["action"], step["params"].get("target")
    candidates: dict[str, list[Candidate]] = {}
    for name, v in step["params"].items():
        candidates.setdefault(name, []).append((_TEMPLATE, 1.0, "template", v))
    for h in hits:
        if h.kind == "template" or action not in h.params or (h.cues and not cue_ok[h.id]):
            continue
        objs = set(h.objects)
        if h.cues:
            level = _CUE
        elif not objs:
            level = _GENERAL
        elif target in objs:
            level = _TARGET
        elif held in objs or (closing_on is not None and closing_on in objs):
            level = _HELD
        else:
            continue
        for name, v in h.params[action].items():
            if name != "target":
                candidates.setdefault(name, []).append((level, h.score, h.id, v))
    return candidates


def _declared_success(tpl: Hit, targets: Sequence[str], dest: str | None, held: str | None) -> list[dict[str, Any]]:
    """The template's ``success`` declaration with its roles filled in: one copy per target when the template
    is repeated for several, each condition once. Empty when the template declares none; a condition on
    ``$held`` is dropped when nothing is known to be held."""
    if not tpl.success:
        return []
    out: list[dict[str, Any]] = []
    for target in targets or (None,):
        for condition in instantiate(tpl.success, {"target": target, "destination": dest, "held": held}):
            if condition not in out:
                out.append(condition)
    return out


def _catalogue(cfg: Config) -> Mapping[str, Any]:
    """``objects.yaml``'s objects (read again only when the file changes: a plan asks several times)."""
    path = Path(cfg.objects_file)
    try:
        stamp = path.stat().st_mtime_ns
    except OSError:
        return {}
    return _catalogue_at(str(path), stamp)


@functools.lru_cache(maxsize=8)
def _catalogue_at(path: str, stamp: int) -> Mapping[str, Any]:
    import yaml

    from arrc_bt import strict

    try:
        data = strict.load_yaml(strict.read_text(Path(path), strict.MAX_CONFIG_BYTES, "config file"), Path(path)) or {}
    except (strict.StrictError, yaml.YAMLError):
        return {}
    objects = data.get("objects") if isinstance(data, dict) else None
    return objects if isinstance(objects, dict) else {}


def _catalogue_notes(cfg: Config, targets: Sequence[str], dest: str | None,
                     steps: Sequence[Mapping[str, Any]]) -> list[str]:
    """Warnings from ``config/objects.yaml``: a target without a tag cannot be observed, one without a grasp
    hint cannot be picked. Notes, not errors: the catalogue may lag behind a new knowledge entry."""
    cat = _catalogue(cfg)
    grasps = any(s["action"] == "DESCEND_TO_GRASP" for s in steps)
    out = []
    for label in [*targets, *([dest] if dest else [])]:
        spec = cat.get(label)
        if not isinstance(spec, dict):
            continue
        if "tag" not in spec:
            out.append(f"warning: the {label} carries no AprilTag in objects.yaml, so no scan can observe it")
        elif grasps and label in targets and "grasp" not in spec:
            out.append(f"warning: the {label} has no grasp hint in objects.yaml")
    return out


def _fmt(v: Any) -> str:
    if isinstance(v, float) and math.isfinite(v):
        return f"{v:g}"
    return str(v)
