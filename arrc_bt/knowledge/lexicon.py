"""The lexicon (``knowledge/lexicon.yaml``) and finding the objects a text names.

Names of objects, destination words and failure phrases are data, so that a new object or a new way of
saying "put" is a line in a YAML file, not a code change. Matching is whole words on a normalised text.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from arrc_bt.failures import FailureKind
from arrc_bt.knowledge.paths import kb_dir
from arrc_bt.plan import is_label


@dataclass(frozen=True)
class Lexicon:
    """``knowledge/lexicon.yaml``: names of objects, destination words and failure phrases, as data."""

    objects: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    destination_markers: tuple[str, ...] = ()
    source_markers: tuple[str, ...] = ()
    determiners: tuple[str, ...] = ()
    ignore_phrases: tuple[str, ...] = ()
    param_aliases: Mapping[str, str] = field(default_factory=dict)
    generic_nouns: tuple[str, ...] = ()
    failure_classes: Mapping[str, tuple[str, ...]] = field(default_factory=dict)

    def check(self) -> list[tuple[str, str]]:
        """Value problems as ``(key, reason)``: a bad label, or a failure class the tree cannot report.

        A ``failure_classes`` key is the :class:`~arrc_bt.failures.FailureKind` its phrases classify a
        reason as; a key that is none would only fail when a replan first meets one of its phrases.
        """
        problems = [(f"objects.{k}", "labels are lower case letters, digits and _")
                    for k in self.objects if not is_label(k)]
        kinds = [kind.value for kind in FailureKind]
        problems += [(f"failure_classes.{k}", f"not a failure kind (known: {', '.join(kinds)})")
                     for k in self.failure_classes if k not in kinds]
        return problems

    def names(self) -> dict[str, set[str]]:
        """Every name of every object label, the label itself (underscores as spaces) included."""
        return {o: {o.replace("_", " "), *(a.lower() for a in al)} for o, al in self.objects.items()}


def load_lexicon(knowledge: str | Path | None = None) -> Lexicon:
    """The lexicon of a knowledge folder (an empty one if the file is absent).

    Raises:
        ConfigError: the file exists but is malformed (file, key, reason).
    """
    from arrc_bt.config import load_dataclass

    path = kb_dir(knowledge) / "lexicon.yaml"
    if not path.is_file():
        return Lexicon()
    return load_dataclass(Lexicon, path)


def normalise(text: str) -> str:
    """Lower case, punctuation to spaces, single spaces: the form phrases are matched in."""
    return " ".join(re.sub(r"[^\w\s-]", " ", text.lower()).replace("_", " ").split())


def has_phrase(padded: str, phrase: str) -> bool:
    """``phrase`` (normalised, optional plural) as whole words in ``padded`` (normalised, space padded)."""
    p = normalise(phrase)
    return bool(p) and re.search(r"(?<![\w-])" + re.escape(p) + r"(?:s|es)?(?![\w-])", padded) is not None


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


def find_mentions(text: str, names: Mapping[str, Iterable[str]], ignore: Iterable[str] = ()) -> list[Mention]:
    """Non-overlapping object mentions, longest name first, in order of appearance.

    Whole words only, with an optional plural ``s``/``es``. When one name belongs to several labels
    (say "container" for a tray and a box), every label is reported at that position; callers disambiguate.
    Words inside an ``ignore`` phrase (the lexicon's ``ignore_phrases``, e.g. "can you") name nothing.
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
            if window[:-1] == list(key[:-1]) and window[-1] in (key[-1], key[-1] + "s", key[-1] + "es"):
                found += [Mention(i, i + n, label, " ".join(key)) for label in sorted(by_name[key])]
                taken[i:i + n] = [True] * n
    return sorted(found, key=lambda m: (m.start, m.label))
