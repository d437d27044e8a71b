"""Text that reaches a person's terminal: untrusted parts made inert, long parts shortened.

Goals, labels, instructions and model output are data from outside. Printed as they are, an ANSI or OSC
escape sequence in them can recolour, hide or rewrite what the operator reads (a fake ``SUCCESS``, a
clickable link, a changed window title), and a 10 MB goal buries the screen. So every character that is not
printable text (C0 and C1 controls but newline and tab, DEL, the bidirectional overrides that reorder what is
shown) is written as its escape (``\\x1b``), and long text is cut with a note of how much was left out.

A reader that goes away (``arrc run … | head``) must not stop a run halfway through a motion: the stream
then drops what is left to print, and the run goes on to its safe end and its record.

:class:`SafeStream` applies :func:`clean` to everything the ``arrc`` command writes, so no print site can
forget it; :func:`shorten` is for the places that echo a whole untrusted value.
"""

from __future__ import annotations

import os
import re
from typing import Any, TextIO

#: Controls (but newline and tab), DEL, C1 controls, and the bidirectional embedding/override/isolate marks.
_UNSAFE = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u200e\u200f\u202a-\u202e\u2066-\u2069]")


def _escape(m: re.Match[str]) -> str:
    c = ord(m.group(0))
    return f"\\x{c:02x}" if c < 0x100 else f"\\u{c:04x}"


def clean(text: str) -> str:
    """``text`` with every control or reordering character shown as its escape, so none takes effect."""
    return _UNSAFE.sub(_escape, text)


def shorten(text: str, limit: int = 200) -> str:
    """``text`` cleaned and, when longer than ``limit`` characters, cut with a note of what was left out."""
    if len(text) <= limit:
        return clean(text)
    return f"{clean(text[:limit])}… ({len(text) - limit} more characters not shown)"


def one_line(text: str, limit: int = 200) -> str:
    """:func:`shorten` with line breaks shown as ``⏎``: for a value quoted inside a one-line message."""
    return shorten(text.replace("\r\n", "\n").replace("\n", "⏎"), limit)


class SafeStream:
    """A text stream that cleans what is written to it, and optionally cuts over-long lines.

    Args:
        inner: the stream to write to (``sys.stdout``, ``sys.stderr``).
        max_line: longest line passed through whole (None: no limit, for machine-readable output).
    """

    def __init__(self, inner: TextIO, max_line: int | None = None):
        self.inner = inner
        self.max_line = max_line
        self.reader_gone = False

    def write(self, text: str) -> int:
        out = clean(text)
        if self.max_line is not None and len(out) > self.max_line:
            out = "\n".join(shorten(line, self.max_line) if len(line) > self.max_line else line
                            for line in out.split("\n"))
        if not self.reader_gone:
            try:
                self.inner.write(out)
            except BrokenPipeError:
                self._lose_reader()
        return len(text)

    def flush(self) -> None:
        if not self.reader_gone:
            try:
                self.inner.flush()
            except BrokenPipeError:
                self._lose_reader()

    def _lose_reader(self) -> None:
        """The reader closed the pipe: drop further output, here and at the interpreter's final flush."""
        self.reader_gone = True
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self.inner.fileno())
            os.close(devnull)
        except (OSError, ValueError, AttributeError):  # not a real file (a test's StringIO): nothing to redirect
            pass

    def writelines(self, lines: Any) -> None:
        for line in lines:
            self.write(line)

    def __getattr__(self, name: str) -> Any:       # flush, fileno, isatty, encoding, ...
        return getattr(self.inner, name)
