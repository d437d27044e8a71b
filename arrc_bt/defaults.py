"""Where the shipped defaults live: the ``config/`` and ``knowledge/`` folders, in a checkout or in the wheel.

In a checkout the top-level ``config/`` and ``knowledge/`` are the defaults, edited in place. An installed
wheel carries copies of both as package data under ``arrc_bt/_defaults/`` (``pyproject.toml`` maps the two
folders into the package, so there is one source and no build step). :func:`config_dir` and
:func:`knowledge_dir` give whichever applies; ``arrc_bt.config.config_dir()`` and
``arrc_bt.knowledge.kb_dir()`` fall back to them when no ``--config``/``--knowledge`` and no
``ARRC_CONFIG``/``ARRC_KNOWLEDGE`` is given.

The copies inside an installed package are not for editing (an upgrade replaces them): ``arrc init DIR``
(:func:`init_folder`) copies them out for a user to change.
"""

from __future__ import annotations

import shutil
from pathlib import Path

#: The folder above the package: the repository root when running from a checkout.
CHECKOUT_ROOT = Path(__file__).resolve().parent.parent
#: Where the wheel puts the copies of ``config/`` and ``knowledge/``.
PACKAGE_DATA = Path(__file__).resolve().parent / "_defaults"
#: Nothing of these is copied out by ``arrc init`` (caches, editor droppings).
_IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", ".*")


def _in_checkout() -> bool:
    """True when this package runs from a source checkout (its ``config/`` beside ``pyproject.toml``)."""
    return (CHECKOUT_ROOT / "pyproject.toml").is_file() and (CHECKOUT_ROOT / "config" / "robot.yaml").is_file()


def config_dir() -> Path:
    """The default config folder: the checkout's ``config/``, else the copy shipped in the package."""
    return CHECKOUT_ROOT / "config" if _in_checkout() else PACKAGE_DATA / "config"


def knowledge_dir() -> Path:
    """The default knowledge folder: the checkout's ``knowledge/``, else the copy shipped in the package."""
    return CHECKOUT_ROOT / "knowledge" if _in_checkout() else PACKAGE_DATA / "knowledge"


def init_folder(dest: str | Path, force: bool = False) -> tuple[Path, Path]:
    """Copy the default ``config/`` and ``knowledge/`` into ``dest`` for a user to edit.

    Args:
        dest: the folder to fill; created when missing.
        force: allow a non-empty ``dest``: the shipped files are written over files of the same name, and
            files of the user's own (new objects, scenes, entries) are kept.

    Returns:
        The two new folders, ``dest/config`` and ``dest/knowledge``.

    Raises:
        FileExistsError: ``dest`` is a non-empty folder (or a file) and ``force`` is not set.
        FileNotFoundError: the defaults themselves are missing (a broken install).
    """
    dest = Path(dest)
    if dest.exists() and not dest.is_dir():
        raise FileExistsError(f"{dest} exists and is not a folder")
    if dest.is_dir() and any(dest.iterdir()) and not force:
        raise FileExistsError(f"{dest} is not empty: choose an empty or new folder, or add --force to write the "
                              "shipped files over it (your own extra files are kept)")
    out = []
    for name, src in (("config", config_dir()), ("knowledge", knowledge_dir())):
        if not src.is_dir():
            raise FileNotFoundError(f"the default {name} folder {src} is missing (a broken install?)")
        out.append(Path(shutil.copytree(src, dest / name, ignore=_IGNORE, dirs_exist_ok=True)))
    return out[0], out[1]
