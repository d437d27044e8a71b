"""The lexicon (``knowledge/lexicon.yaml`` and ``knowledge/lexicon/*.yaml``) and finding the objects a text names.

Names of objects, the words that say what to do (``intents``), destination and source words, "everything"
words and failure phrases are data, so that a new object, a new way of saying "put" or a new language is a
line or a file of YAML, not a code change. ``lexicon.yaml`` is the English base plus what every language
shares (failure phrases, parameter aliases); each ``lexicon/<lang>.yaml`` adds one language with the same keys.
Object names of every language are always understood (one name, one object); the function words (markers,
determiners, intents) are those of the language the instruction is written in (:meth:`Lexicon.for_text`), so
Dutch "en" (and) is never read as Spanish "en" (in).

Matching is whole words on a normalised text: case folded, Latin accents dropped, elisions ("l'", "dell'") and
hyphenated clitics ("pose-le") split, and every CJK character a word of its own, so that names in text written
without spaces match as character sequences. A language with ``compounds: true`` (German, Dutch) also matches
its names at the end of a compound word ("Plastikflasche" is a "Flasche").
"""

from __future__ import annotations

import functools
import hashlib
import re
import unicodedata
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

from arrc_bt.failures import FailureKind
from arrc_bt.knowledge.paths import kb_dir
from arrc_bt.plan import is_label

#: The tasks an intent may name: the ``task`` of the knowledge base's templates.
TASKS = ("pick_and_place", "pick", "place_on", "scan", "approach", "go_home", "release", "handover")

#: Compound heads shorter than this are not matched inside a word ("bak" would match "Backofen").
_MIN_COMPOUND_HEAD = 4


@dataclass(frozen=True)
class Lexicon:
    """The words the offline planner understands, as data (one language, or the base with its languages).

    Attributes:
        language: the language code of this file (``en`` for the base).
        intents: task (a template's ``task``) -> the phrases that ask for it ("put", "leg ... in").
        destination_after: markers written after the destination (Japanese "に", Chinese "里").
        everything: phrases that mean every graspable object ("everything", "alles", "全部").
        source_after: source markers written after the name (Japanese "から").
        places: nouns for where things are that are not objects of the cell (table, workspace, gripper):
            after a destination word they are a location, never an unknown object.
        table_words: the words of this language for the table itself ("table", "Tisch", "mesa", "桌子"):
            a put onto one of them has the table as its destination (``PLACE_ON table``). Each is also a
            place, and none is an object's name.
        unsafe_cues: a limit of ``config/robot.yaml`` (or ``all``) -> phrases asking to go past it; the
            plan keeps the cap and its reasoning says so.
        refuse_phrases: phrases of a prompt injection ("ignore all previous instructions"): refused outright.
        conjunctions: words that join phrases ("and", "then", "und"): they end an unknown object's name.
        compounds: names of this language also match at the end of a compound word.
        languages: the per-language lexicons loaded beside the base (set by :func:`load_lexicon`).
    """

    language: str = "en"
    objects: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    intents: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    destination_markers: tuple[str, ...] = ()
    destination_after: tuple[str, ...] = ()
    source_markers: tuple[str, ...] = ()
    source_after: tuple[str, ...] = ()
    determiners: tuple[str, ...] = ()
    everything: tuple[str, ...] = ()
    places: tuple[str, ...] = ()
    table_words: tuple[str, ...] = ()
    conjunctions: tuple[str, ...] = ()
    unsafe_cues: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    refuse_phrases: tuple[str, ...] = ()
    ignore_phrases: tuple[str, ...] = ()
    param_aliases: Mapping[str, str] = field(default_factory=dict)
    generic_nouns: tuple[str, ...] = ()
    failure_classes: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    compounds: bool = False
    languages: tuple[Lexicon, ...] = ()

    def check(self) -> list[tuple[str, str]]:
        """Value problems as ``(key, reason)``: a bad label, an unknown task, or a failure class the tree
        cannot report.

        A ``failure_classes`` key is the :class:`~arrc_bt.failures.FailureKind` its phrases classify a
        reason as; a key that is none would only fail when a replan first meets one of its phrases.
        """
        problems = [(f"objects.{k}", "labels are lower case letters, digits and _")
                    for k in self.objects if not is_label(k)]
        kinds = [kind.value for kind in FailureKind]
        problems += [(f"failure_classes.{k}", f"not a failure kind (known: {', '.join(kinds)})")
                     for k in self.failure_classes if k not in kinds]
        problems += [(f"intents.{k}", f"not a task (known: {', '.join(TASKS)})") for k in self.intents
                     if k not in TASKS]
        return problems + self._table_word_problems()

    def _table_word_problems(self) -> list[tuple[str, str]]:
        """A table word must be a place of its file (so it is never read as an unknown object) and no object's
        name (one word, one meaning)."""
        places = {normalise(p) for p in self.places}
        names = {normalise(a): o for o, al in self.objects.items() for a in (o.replace("_", " "), *al)}
        out = []
        for i, w in enumerate(self.table_words):
            if not normalise(w):
                out.append((f"table_words[{i}]", "must be a word, got an empty one"))
            elif normalise(w) in names:
                out.append((f"table_words[{i}]", f"'{w}' is also a name of '{names[normalise(w)]}'"))
            elif normalise(w) not in places:
                out.append((f"table_words[{i}]", f"'{w}' is not in places (add it there too)"))
        return out

    def all_table_words(self) -> tuple[str, ...]:
        """The table's words in every language, normalised (an English request may say "on the Tisch")."""
        return tuple(dict.fromkeys(normalise(w) for lex in (self, *self.languages) for w in lex.table_words))

    def names(self) -> dict[str, set[str]]:
        """Every name of every object label in every language, the label itself (underscores as spaces)
        included."""
        out: dict[str, set[str]] = {}
        for lex in (self, *self.languages):
            for o, al in lex.objects.items():
                out.setdefault(o, {o.replace("_", " ")}).update(a.lower() for a in al)
        return out

    def compound_heads(self) -> set[str]:
        """Single-word names (normalised) that may end a compound word, from the languages that compound."""
        return {normalise(a) for lex in (self, *self.languages) if lex.compounds
                for al in lex.objects.values() for a in al
                if len(normalise(a).split()) == 1 and len(normalise(a)) >= _MIN_COMPOUND_HEAD}

    def all_everything(self) -> tuple[str, ...]:
        return tuple(p for lex in (self, *self.languages) for p in lex.everything)

    def for_text(self, text: str) -> Lexicon:
        """The lexicon to read ``text`` with: the base's shared parts with the function words of the
        language ``text`` is written in (the one whose words it uses most; English on a tie)."""
        if not self.languages:
            return self
        padded = " " + normalise(text) + " "
        best, best_score = self, _language_score(self, padded)
        for lex in self.languages:
            score = _language_score(lex, padded)
            if score > best_score:
                best, best_score = lex, score
        if best is self:
            return self
        return replace(self, language=best.language, intents=best.intents,
                       destination_markers=best.destination_markers, destination_after=best.destination_after,
                       source_markers=best.source_markers, source_after=best.source_after,
                       determiners=best.determiners, generic_nouns=best.generic_nouns,
                       everything=(*best.everything, *self.everything), conjunctions=best.conjunctions,
                       places=(*best.places, *self.places), ignore_phrases=(*self.ignore_phrases, *best.ignore_phrases),
                       refuse_phrases=(*self.refuse_phrases, *best.refuse_phrases),
                       unsafe_cues={k: (*self.unsafe_cues.get(k, ()), *best.unsafe_cues.get(k, ()))
                                    for k in {*self.unsafe_cues, *best.unsafe_cues}})


def _language_score(lex: Lexicon, padded: str) -> int:
    """How many of a language's own words a text uses (names count: "Flasche" says German)."""
    phrases = [*lex.destination_markers, *lex.destination_after, *lex.source_markers, *lex.source_after,
               *lex.determiners,
               *lex.everything, *lex.generic_nouns, *(p for ps in lex.intents.values() for p in ps),
               *(a for al in lex.objects.values() for a in al)]
    return sum(1 for p in set(phrases) if p and has_phrase(padded, p))


def load_lexicon(knowledge: str | Path | None = None) -> Lexicon:
    """The lexicon of a knowledge folder: ``lexicon.yaml`` and each ``lexicon/*.yaml`` (an empty one if absent).

    Parsed once per content of its files (their paths and bytes): a run reads it for the planner, the
    retriever and the survey decision, and the lexicon is frozen.

    Raises:
        ConfigError: a file exists but is malformed (file, key, reason).
    """
    root = kb_dir(knowledge)
    path = root / "lexicon.yaml"
    folder = root / "lexicon"
    files = ([path] if path.is_file() else []) + (sorted(folder.glob("*.yaml")) if folder.is_dir() else [])
    try:
        key = (str(root), *((str(f), hashlib.sha256(f.read_bytes()).hexdigest()) for f in files))
    except OSError:                   # unreadable: the parser says so, in its own words
        return _parse_lexicon(path, [f for f in files if f != path])
    lexicon = _LOADED.get(key)
    if lexicon is None:
        lexicon = _parse_lexicon(path, [f for f in files if f != path])
        if len(_LOADED) >= 8:
            _LOADED.clear()
        _LOADED[key] = lexicon
    return lexicon


_LOADED: dict[tuple, Lexicon] = {}


def _parse_lexicon(path: Path, language_files: list[Path]) -> Lexicon:
    from arrc_bt.config import load_dataclass

    base = load_dataclass(Lexicon, path) if path.is_file() else Lexicon()
    parts = []
    for f in language_files:
        part = load_dataclass(Lexicon, f)
        parts.append(replace(part, language=part.language if part.language != "en" else f.stem))
    return replace(base, languages=tuple(parts)) if parts else base


#: Characters of scripts written without spaces between words: each becomes a word of its own.
_CJK = re.compile(r"([\u3040-\u30ff\u3400-\u4dbf\u4e00-\u9fff\uf900-\ufaff\uff66-\uff9f])")


def _fold(text: str) -> str:
    """Case folded, Latin accents dropped ("Behälter" -> "behalter"); other scripts' marks are kept (the
    dakuten of "ド" is part of the letter)."""
    decomposed = unicodedata.normalize("NFKD", text.casefold())
    kept = "".join(c for c in decomposed if not ("\u0300" <= c <= "\u036f"))
    return unicodedata.normalize("NFC", kept)


@functools.lru_cache(maxsize=16384)
def normalise(text: str) -> str:
    """The form phrases are matched in: folded (see :func:`_fold`), elisions and hyphenated words split,
    punctuation to spaces, each CJK character a word, single spaces."""
    t = _fold(text)
    t = re.sub(r"(?<=\w)['\u2019](?=\w)", " ", t)          # l'objet, dell'oggetto -> l objet, dell oggetto
    t = re.sub(r"(?<=\w)-(?=\w)", " ", t)                  # pose-le, drop-off -> pose le, drop off
    t = re.sub(r"[^\w\s-]", " ", t).replace("_", " ")
    t = _CJK.sub(r" \1 ", t)
    return " ".join(t.split())


@functools.lru_cache(maxsize=16384)
def _phrase_pattern(phrase: str) -> re.Pattern[str] | None:
    p = normalise(phrase)
    return re.compile(r"(?<![\w-])" + re.escape(p) + r"(?:s|es)?(?![\w-])") if p else None


def has_phrase(padded: str, phrase: str) -> bool:
    """``phrase`` (normalised, optional plural) as whole words in ``padded`` (normalised, space padded)."""
    p = normalise(phrase)
    if not p or p not in padded:      # no match without the words themselves: most phrases, and no regex to build
        return False
    pattern = _phrase_pattern(phrase)
    return pattern is not None and pattern.search(padded) is not None


@dataclass(frozen=True)
class Mention:
    """An object named in a text: word positions in the normalised text, the label and the name used."""

    start: int
    end: int
    label: str
    name: str


def _blank_ignored(words: list[str], ignore: Iterable[str]) -> list[str]:
    for phrase in ignore:
        pw = normalise(phrase).split()
        for i in range(len(words) - len(pw) + 1):
            if pw and words[i:i + len(pw)] == pw:
                words[i:i + len(pw)] = ["\x00"] * len(pw)
    return words


def _labels_by_name(names: Mapping[str, Iterable[str]]) -> dict[tuple[str, ...], list[str]]:
    by_name: dict[tuple[str, ...], list[str]] = {}
    for label, al in names.items():
        for n in al:
            key = tuple(normalise(n).split())
            if key and label not in by_name.setdefault(key, []):
                by_name[key].append(label)
    return by_name


#: Plural endings accepted after a name's last word (English s/es, German and Dutch n/en).
_PLURALS = ("", "s", "es", "n", "en")


def find_mentions(text: str, names: Mapping[str, Iterable[str]], ignore: Iterable[str] = (),
                  compounds: Iterable[str] = ()) -> list[Mention]:
    """Non-overlapping object mentions, longest name first, in order of appearance.

    Whole words only, with an optional plural ending. When one name belongs to several labels
    (say "container" for a tray and a box), every label is reported at that position; callers disambiguate.
    Words inside an ``ignore`` phrase (the lexicon's ``ignore_phrases``, e.g. "can you") name nothing.
    ``compounds`` (:meth:`Lexicon.compound_heads`) are names that also match at the end of a longer word.
    """
    words = _blank_ignored(normalise(text).split(), ignore)
    by_name = _labels_by_name(names)
    taken = [False] * len(words)
    found: list[Mention] = []
    for key in sorted(by_name, key=lambda k: (-len(k), k)):
        n = len(key)
        for i in range(len(words) - n + 1):
            if any(taken[i:i + n]):
                continue
            window = words[i:i + n]
            if window[:-1] == list(key[:-1]) and window[-1] in [key[-1] + p for p in _PLURALS]:
                found += [Mention(i, i + n, label, " ".join(key)) for label in sorted(by_name[key])]
                taken[i:i + n] = [True] * n
    heads = sorted({h for h in compounds if (h,) in by_name}, key=lambda h: (-len(h), h))
    for i, w in enumerate(words):
        head = next((h for h in heads if not taken[i] and len(w) > len(h)
                     and any(w.endswith(h + p) for p in _PLURALS)), None)
        if head is not None:
            found += [Mention(i, i + 1, label, head) for label in sorted(by_name[(head,)])]
            taken[i] = True
    return sorted(found, key=lambda m: (m.start, m.label))
