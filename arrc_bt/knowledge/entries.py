"""Knowledge entries: parsing and checking one ``knowledge/*.md`` file, and loading a whole folder.

Each entry is a markdown file with YAML front matter. A bad entry fails loading with its file and the
reason, instead of silently teaching the planner something unsafe: every parameter suggestion is checked
against the plan's bounds for the loaded config (:mod:`arrc_bt.knowledge.params`), a template's steps must
form a valid plan once its roles are filled in, and its ``success`` declaration must be well formed
(:func:`arrc_bt.success.check_declaration`).
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from arrc_bt import strict
from arrc_bt.config import Config
from arrc_bt.failures import FailureKind
from arrc_bt.knowledge.lexicon import load_lexicon
from arrc_bt.knowledge.params import ROLES, check_params, expand_params, is_placeholder, resolve_flat
from arrc_bt.knowledge.paths import kb_dir, model_path
from arrc_bt.plan import ACTIONS, PlanError, is_label, validate

KINDS = ("primitive", "template", "safety", "affordance")
MIN_TOKENS, MAX_TOKENS = 50, 400
_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$")
_FRONT_KEYS = ("id", "kind", "objects", "tags", "title", "params", "aliases",
               "task", "requires", "cues", "steps", "success", "recovery")


class KnowledgeError(ValueError):
    """One or more knowledge entries are malformed.

    Attributes:
        problems: ``(file, reason)`` pairs, every problem found in the knowledge folder.
    """

    def __init__(self, problems: list[tuple[str, str]]):
        self.problems = problems
        super().__init__("invalid knowledge entries:\n" + "\n".join(f"  {f}: {r}" for f, r in problems))


@dataclass(frozen=True)
class Recovery:
    """How an entry says to recover from one class of runtime failure (classes are named in lexicon.yaml)."""

    failure: str
    params: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    attempts: int = 1


@dataclass(frozen=True, kw_only=True)
class EntryContent:
    """What an entry says, shared by a parsed :class:`Entry` and a retrieved ``Hit``.

    ``params`` maps an action name to parameter values for that action (e.g. ``{"DESCEND_TO_GRASP":
    {"speed_mm_s": 20}}``). Templates add ``task``, ``requires`` (roles the instruction must name), ``cues``
    (phrases that signal the task), ``steps`` (plan steps whose labels may be ``$target`` or
    ``$destination``) and ``success`` (the conditions that mean the task is done, in the format of
    :mod:`arrc_bt.success`, with the same placeholders).
    """

    id: str
    kind: str
    objects: tuple[str, ...] = ()
    tags: tuple[str, ...] = ()
    title: str = ""
    path: str = ""
    params: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    aliases: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    task: str = ""
    requires: tuple[str, ...] = ()
    cues: tuple[str, ...] = ()
    steps: tuple[Mapping[str, Any], ...] = ()
    success: tuple[dict[str, Any], ...] = ()
    recovery: Recovery | None = None


@dataclass(frozen=True, kw_only=True)
class Entry(EntryContent):
    """One parsed and checked knowledge entry: its content plus the file facts the index needs."""

    body: str
    sha256: str
    tokens: int
    warnings: tuple[str, ...] = ()

    def document(self) -> str:
        """The text that is embedded: title, objects and tags first, since the model reads 256 word pieces."""
        head = self.title or self.id.replace("-", " ")
        bits = [head + "."]
        if self.objects:
            bits.append("Objects: " + ", ".join(self.objects) + ".")
        if self.tags:
            bits.append("Tags: " + ", ".join(self.tags) + ".")
        if self.cues:
            bits.append("Instructions like: " + "; ".join(self.cues) + ".")
        return " ".join(bits) + "\n" + self.body


_TOKENIZER: Any = None


def count_tokens(text: str) -> int:
    """Word pieces of the embedding model's tokenizer (the `tokenizers` library loads it in milliseconds)."""
    global _TOKENIZER
    if _TOKENIZER is None:
        try:
            from tokenizers import Tokenizer

            _TOKENIZER = Tokenizer.from_file(str(Path(model_path()) / "tokenizer.json"))
            _TOKENIZER.no_truncation()       # the file truncates at 128 word pieces; we want the true length
            _TOKENIZER.no_padding()
        except Exception:          # no tokenizer file: a conservative approximation is still a fair bound
            _TOKENIZER = False
    if _TOKENIZER is False:
        return len(re.findall(r"\w+|[^\w\s]", text))
    return len(_TOKENIZER.encode(text, add_special_tokens=False).ids)


# ------------------------------------------------------------------------------------- front matter


def _split_front_matter(text: str) -> tuple[str, str] | None:
    if not text.startswith("---"):
        return None
    m = re.match(r"^---[ \t]*\r?\n(.*?)\r?\n---[ \t]*(?:\r?\n|$)(.*)$", text, re.S)
    if not m:
        return None
    return m.group(1), m.group(2)


class _FrontMatterLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # type: ignore[misc]
    """YAML with only true/false as booleans (as YAML 1.2): ``on``, ``yes``, ``no``, ``off`` stay words.

    ``placed: {object: $target, on: $destination}`` must keep its ``on`` key; YAML 1.1 would read it as True.
    libyaml's parser when PyYAML has it (the resolver and constructor stay PyYAML's, so the values are the
    same): the pure-Python scanner was most of an entry's parse, a tenth of what indexing it costs.
    """


_FrontMatterLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag != "tag:yaml.org,2002:bool"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
_FrontMatterLoader.add_implicit_resolver(
    "tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF"))


def _read_front_matter(raw: bytes) -> tuple[dict[str, Any], str] | str:
    """``(front matter, body)``, or the one reason the file cannot be read as an entry."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        return f"not UTF-8 text: {exc}"
    parts = _split_front_matter(text)
    if parts is None:
        return "no front matter: the file must start with '---', YAML keys, then '---'"
    try:
        fm = strict.load_yaml(parts[0], "front matter", _FrontMatterLoader)   # duplicate keys refused
    except (yaml.YAMLError, strict.StrictError) as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 2}" if mark else ""
        return f"bad front matter{where}: {getattr(exc, 'problem', exc)}"
    if not isinstance(fm, dict):
        return f"bad front matter: expected YAML keys, got {fm!r}"
    return fm, parts[1].strip()


def _fold_loose_params(fm: dict[str, Any], aliases: Mapping[str, str]) -> tuple[dict[str, Any], list[str]]:
    """Unknown keys are reported, and a top-level key that names a plan parameter is read as one.

    Unknown keys are kept out of the index but do not fail it: authors add their own notes (source,
    reviewer, ...); they are reported, since a typo such as ``parms`` would otherwise go unnoticed. A key
    such as ``speed_mm_s: 40`` beside ``params`` moves under ``params``, so a value meant as a limit is never
    silently skipped.
    """
    loose = {str(k): v for k, v in fm.items() if str(k) not in _FRONT_KEYS and resolve_flat(str(k), aliases)[0]}
    warnings = [f"unknown front-matter key {k!r} ignored (known: {', '.join(_FRONT_KEYS)})"
                for k in sorted(map(str, fm)) if k not in _FRONT_KEYS and k not in loose]
    warnings += [f"front-matter key {k!r} read as a parameter (put it under params:)" for k in sorted(loose)]
    if loose:
        params = fm.get("params")
        fm = {**fm, "params": {**loose, **params} if isinstance(params, dict) else (params or loose)}
    return fm, warnings


def _str_list(raw: Any, key: str, is_valid: Callable[[Any], bool] | None = None) -> tuple[tuple[str, ...], list[str]]:
    if raw is None:
        return (), []
    if isinstance(raw, str):
        raw = [raw]
    if not isinstance(raw, list) or not all(isinstance(v, str) and v.strip() for v in raw):
        return (), [f"{key} must be a list of non-empty strings, got {raw!r}"]
    bad = [v for v in raw if is_valid is not None and not is_valid(v)]
    if bad:
        return (), [f"{key}: {bad!r} are not valid object labels (lower case, digits, underscore)"]
    return tuple(raw), []


# ------------------------------------------------------------------------------------- the fields


def _parse_id_kind(fm: Mapping[str, Any]) -> tuple[Any, Any, list[str]]:
    problems = []
    entry_id = fm.get("id")
    if isinstance(entry_id, int) and not isinstance(entry_id, bool):
        entry_id = str(entry_id)
    if entry_id is None or entry_id == "":
        problems.append("missing 'id'")
    elif not isinstance(entry_id, str) or not _ID_RE.match(entry_id):
        problems.append(f"id {entry_id!r} must be 1-128 characters of letters, digits, '-', '_', '.'")
    kind = fm.get("kind")
    if kind not in KINDS:
        problems.append(f"unknown kind {kind!r} (known: {', '.join(KINDS)})" if kind is not None
                        else f"missing 'kind' (one of {', '.join(KINDS)})")
    return entry_id, kind, problems


def _parse_objects(raw: Any) -> tuple[tuple[str, ...], list[str]]:
    """Object labels; ``Mug`` and ``water bottle`` are read as the labels ``mug`` and ``water_bottle``."""
    if isinstance(raw, str):
        raw = [raw]
    if isinstance(raw, list):
        raw = [o.strip().lower().replace(" ", "_") if isinstance(o, str) else o for o in raw]
    return _str_list(raw, "objects", is_label)


def _parse_aliases(raw: Any) -> tuple[dict[str, tuple[str, ...]], list[str]]:
    aliases: dict[str, tuple[str, ...]] = {}
    if raw is None:
        return aliases, []
    if not isinstance(raw, dict):
        return aliases, [f"aliases must map an object label to a list of names, got {raw!r}"]
    problems = []
    for label, names in raw.items():
        got, p = _str_list(names, f"aliases.{label}")
        problems += p
        if not is_label(label):
            problems.append(f"aliases: {label!r} is not a valid object label")
        else:
            aliases[label] = tuple(n.lower() for n in got)
    return aliases, problems


def _parse_recovery(raw: Any, cfg: Config, aliases: Mapping[str, str]) -> tuple[Recovery | None, list[str]]:
    if raw is None:
        return None, []
    if not isinstance(raw, dict) or not isinstance(raw.get("failure"), str) \
            or set(raw) - {"failure", "params", "attempts"}:
        return None, [f"recovery must be a mapping with 'failure', optional 'params' and 'attempts', got {raw!r}"]
    problems = check_params(raw.get("params"), cfg, "recovery.params", aliases=aliases)[0]
    if raw["failure"] not in {k.value for k in FailureKind}:      # it would load and never match a failure
        problems.append(f"recovery.failure: {raw['failure']!r} is not a failure kind "
                        f"(known: {', '.join(k.value for k in FailureKind)})")
    attempts = raw.get("attempts", 1)
    if isinstance(attempts, bool) or not isinstance(attempts, int) or attempts < 0:
        return None, [*problems, f"recovery.attempts must be an integer >= 0, got {attempts!r}"]
    return Recovery(raw["failure"], expand_params(raw.get("params"), aliases).by_action, attempts), problems


def _hover_problems(params: Mapping[str, Mapping[str, Any]], objects: tuple[str, ...], cfg: Config,
                    where: str) -> list[str]:
    """An entry's APPROACH_OBJECT hover must clear every object it applies to (its ``objects``; all the library's
    graspable objects when it names none) with the jaws as they may be, closed: the validator's geometric floor
    (:func:`arrc_bt.safety.clearance.hover_floor`) with no OPEN_GRIPPER known before the approach."""
    from arrc_bt.plan import object_library
    from arrc_bt.safety.clearance import hover_floor

    hover = params.get("APPROACH_OBJECT", {}).get("hover_mm")
    if hover is None:
        return []
    library = object_library(cfg)
    labels = [o for o in objects if o in library] if objects else library.labels()
    floors = [f for f in (hover_floor(o, library[o], cfg.gripper.finger_below_tcp_mm, None,
                                      cfg.robot.executor.jaw_margin_mm) for o in labels) if f is not None]
    worst = max(floors, key=lambda f: f.floor_mm, default=None)
    problem = worst.problem(float(hover)) if worst is not None else None
    return [f"{where}: APPROACH_OBJECT.{problem}"] if problem else []


def _check_template_steps(steps: Any, entry_id: str, cfg: Config) -> list[str]:
    """A template's steps must form a valid plan once its roles are filled in."""
    if not isinstance(steps, list) or not steps:
        return ["a template needs a non-empty 'steps' list"]
    problems = []
    for i, s in enumerate(steps):
        if not isinstance(s, dict) or set(s) - {"action", "params"} or "action" not in s:
            problems.append(f"steps[{i}] must be a mapping with 'action' and optional 'params', got {s!r}")
            continue
        if s["action"] not in ACTIONS:
            problems.append(f"steps[{i}]: unknown action {s['action']!r} (known: {', '.join(ACTIONS)})")
            continue
        problems += check_params({s["action"]: s.get("params") or {}}, cfg, f"steps[{i}]", allow_roles=True)[0]
    if problems:
        return problems
    fill = {"$target": "entry_target", "$destination": "entry_destination"}
    doc = {"goal": f"template {entry_id}", "steps": [
        {"action": s["action"], "params": {k: fill.get(v, v) if isinstance(v, str) else v
                                           for k, v in (s.get("params") or {}).items()}} for s in steps]}
    try:
        validate(doc, cfg)
    except PlanError as exc:
        problems += [f"template steps do not form a valid plan: {i}" for i in exc.issues]
    return problems


def _roles_used(value: Any) -> set[str]:
    if is_placeholder(value):
        return {value[1:]}
    if isinstance(value, Mapping):
        return set().union(*(_roles_used(v) for v in value.values()))
    if isinstance(value, list):
        return set().union(*(_roles_used(v) for v in value))
    return set()


def _parse_success(fm: Mapping[str, Any], kind: Any, requires: tuple[str, ...]
                   ) -> tuple[tuple[dict[str, Any], ...], list[str]]:
    """A template's ``success`` declaration; a role it names must be one the template requires or its steps use."""
    if "success" not in fm:
        return (), []
    raw = fm["success"]
    if kind != "template":
        return (), ["success: only templates may declare 'success' (what a task's success means)"]
    from arrc_bt.success import check_declaration

    problems = [p if p.startswith("success") else f"success: {p}" for p in check_declaration(raw, allow_roles=True)]
    if problems:
        return (), problems
    missing = sorted(_roles_used(raw) - set(requires) - _roles_used(list(fm.get("steps") or [])))
    if missing:
        return (), [f"success: names ${', $'.join(missing)}, which neither 'requires' nor the steps use "
                    f"(the planner would have nothing to fill it with)"]
    return tuple(dict(item) for item in raw), []


def _parse_task(fm: Mapping[str, Any], kind: Any, entry_id: Any, cfg: Config) -> tuple[str, list[str]]:
    """A template's ``task`` name and steps; other kinds must not have steps."""
    task = fm.get("task", "")
    if kind != "template":
        return task, ["only templates may have 'steps'"] if "steps" in fm else []
    problems = [] if isinstance(task, str) and task else ["a template needs a 'task' name"]
    return task, problems + _check_template_steps(fm.get("steps"), str(entry_id), cfg)


def _check_length(body: str) -> tuple[int, list[str], list[str]]:
    tokens = count_tokens(body)
    if tokens > MAX_TOKENS:
        return tokens, [f"too long: {tokens} tokens, the maximum is {MAX_TOKENS}"], []
    if tokens < MIN_TOKENS:
        return tokens, [], [f"short: {tokens} tokens, entries should have at least {MIN_TOKENS} to retrieve well"]
    return tokens, [], []


def parse_entry(path: Path, cfg: Config, root: Path | None = None,
                param_aliases: Mapping[str, str] | None = None) -> tuple[Entry | None, list[str]]:
    """Parse and check one markdown file.

    Returns:
        ``(entry, [])`` or ``(None, reasons)``; reasons never mention another file.
    """
    raw = path.read_bytes()
    read = _read_front_matter(raw)
    if isinstance(read, str):
        return None, [read]
    aliases = param_aliases or {}
    fm, warnings = _fold_loose_params(read[0], aliases)
    entry_id, kind, problems = _parse_id_kind(fm)
    objects, p = _parse_objects(fm.get("objects"))
    tags, p2 = _str_list(fm.get("tags"), "tags")
    p3, w = check_params(fm.get("params"), cfg, "params", aliases=aliases)
    problems += p + p2 + p3 + (_hover_problems(expand_params(fm.get("params"), aliases).by_action, objects, cfg,
                                               "params") if not p3 else [])
    warnings += w
    entry_aliases, p = _parse_aliases(fm.get("aliases"))
    requires, p2 = _str_list(fm.get("requires"), "requires")
    cues, p3 = _str_list(fm.get("cues"), "cues")
    problems += p + p2 + p3 + [f"requires: unknown role {r!r} (known: {', '.join(ROLES)})"
                               for r in requires if r not in ROLES]
    task, p = _parse_task(fm, kind, entry_id, cfg)
    success, p2 = _parse_success(fm, kind, requires)
    recovery, p3 = _parse_recovery(fm.get("recovery"), cfg, aliases)
    tokens, p4, w = _check_length(read[1])
    problems += p + p2 + p3 + p4
    warnings += w
    if problems:
        return None, problems
    title = fm.get("title", "")
    return Entry(
        id=entry_id, kind=kind, objects=objects, tags=tags, title=title if isinstance(title, str) else str(title),
        body=read[1], path=str(path.relative_to(root)) if root else str(path),
        sha256=hashlib.sha256(raw).hexdigest(), tokens=tokens,
        params=expand_params(fm.get("params"), aliases).by_action, aliases=entry_aliases, task=task,
        requires=requires, cues=tuple(c.lower() for c in cues), steps=tuple(fm.get("steps") or ()),
        success=success, recovery=recovery, warnings=tuple(warnings),
    ), []


def load_entries(cfg: Config, knowledge: str | Path | None = None) -> list[Entry]:
    """Parse every ``*.md`` in the knowledge folder and its sub-folders (README.md excepted), sorted by path.

    Raises:
        KnowledgeError: every malformed file with its reason, including duplicate ids (naming both files).
    """
    root = kb_dir(knowledge)
    if not root.is_dir():
        raise KnowledgeError([(str(root), "knowledge folder not found")])
    problems: list[tuple[str, str]] = []
    entries: list[Entry] = []
    seen: dict[str, str] = {}
    try:
        aliases = load_lexicon(root).param_aliases
    except ValueError as exc:          # ConfigError: the lexicon itself is malformed
        raise KnowledgeError([(str(root / "lexicon.yaml"), str(exc))]) from None
    for path in sorted(root.rglob("*.md")):
        if path.name.lower() == "readme.md":
            continue
        entry, why = parse_entry(path, cfg, root, aliases)
        problems += [(str(path), r) for r in why]
        if entry is None:
            continue
        if entry.id in seen:
            problems.append((str(path), f"duplicate id {entry.id!r} (also in {seen[entry.id]})"))
            continue
        seen[entry.id] = str(path)
        entries.append(entry)
    problems += _hijack_problems(entries, root, cfg)
    if problems:
        raise KnowledgeError(problems)
    return entries


# ------------------------------------------------------------------------------- names and cues


def _name_owners(entries: list[Entry], root: Path, cfg: Config) -> dict[str, dict[str, str]]:
    """Every object name (normalised) -> {label: where it is given}: the cell's labels (``objects.yaml``), the
    lexicon's names, and every entry's objects and aliases."""
    from arrc_bt.knowledge.lexicon import normalise
    from arrc_bt.plan import object_library

    owners: dict[str, dict[str, str]] = {}

    def own(name: str, label: str, where: str) -> None:
        owners.setdefault(normalise(name), {}).setdefault(label, where)

    for label in object_library(cfg).labels():
        own(label.replace("_", " "), label, f"{cfg.objects_file}: objects.{label}")
    for label, names in load_lexicon(root).objects.items():
        own(label.replace("_", " "), label, f"{root / 'lexicon.yaml'}: objects.{label}")
        for n in names:
            own(n, label, f"{root / 'lexicon.yaml'}: objects.{label}")
    for e in entries:
        for label in e.objects:
            own(label.replace("_", " "), label, f"{e.path}: objects")
        for label, names in e.aliases.items():
            for n in names:
                own(n, label, f"{e.path}: aliases.{label}")
    return owners


def _hijack_problems(entries: list[Entry], root: Path, cfg: Config) -> list[tuple[str, str]]:
    """Knowledge that would make the planner mistake one object, or every instruction, for another.

    An entry names only its own objects; an alias may not be a name another object already has (in
    ``objects.yaml``, the lexicon or another entry: one name, one object); a cue may not name an object the
    entry is not about (its parameters would follow that object's name), nor be only function words (the
    lexicon's determiners and generic nouns: a cue of ``the`` matches every instruction).
    """
    from arrc_bt.knowledge.lexicon import find_mentions, normalise

    owners = _name_owners(entries, root, cfg)
    names: dict[str, set[str]] = {}
    for name, labels in owners.items():
        for label in labels:
            names.setdefault(label, set()).add(name)
    lexicon = load_lexicon(root)
    stop = {w for phrase in (*lexicon.determiners, *lexicon.generic_nouns) for w in normalise(phrase).split()}
    problems = []
    for e in entries:
        where = str(root / e.path)
        for label, aliases in e.aliases.items():
            if label not in e.objects:
                problems.append((where, f"aliases.{label}: names for {label!r}, which is not one of this entry's "
                                        f"objects {list(e.objects)} (an entry names only its own objects)"))
            for n in aliases:
                others = {o: w for o, w in owners.get(normalise(n), {}).items() if o != label}
                problems += [(where, f"aliases.{label}: {n!r} already names {o!r} ({w}): one name, one object")
                             for o, w in sorted(others.items())]
        for cue in e.cues:
            words = normalise(cue).split()
            if words and set(words) <= stop:
                problems.append((where, f"cues: {cue!r} is only function words (the lexicon's determiners and "
                                        "generic nouns): it would match almost any instruction"))
                continue
            named = sorted({m.label for m in find_mentions(cue, names, lexicon.ignore_phrases)} - set(e.objects))
            problems += [(where, f"cues: {cue!r} names the {o!r}, which this entry is not about (its objects: "
                                 f"{list(e.objects)}): its parameters would apply whenever the {o} is named")
                         for o in named]
    return problems
