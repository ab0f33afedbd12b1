"""Source text and spans: a file's text in, 1-based line/column positions out."""

from __future__ import annotations

import bisect
import re
from dataclasses import dataclass, field

# The largest program text read: bigger files are refused before any work is done on them.
MAX_SOURCE_BYTES = 8 * 1024 * 1024

# A line ends at "\n", "\r\n" or a lone "\r" (old Mac files).
_LINE_BREAK = re.compile(r"\r\n?|\n")
_LONE_CR = re.compile(r"\r(?!\n)")


@dataclass(frozen=True, slots=True)
class Span:
    """A half-open region of one source file.

    Lines and columns are 1-based; columns count code points. ``end_col`` is
    exclusive. ``start``/``end`` are 0-based offsets into the text. Nodes the
    compiler invents carry ``synthetic=True`` and the span of the construct
    that caused them.
    """

    line: int
    col: int
    end_line: int
    end_col: int
    start: int
    end: int
    synthetic: bool = False

    def as_synthetic(self) -> Span:
        """The same region, marked as belonging to a node the compiler invented."""
        return Span(self.line, self.col, self.end_line, self.end_col, self.start, self.end, True)

    def to(self, other: Span) -> Span:
        """The span from the start of self to the end of other."""
        return Span(self.line, self.col, other.end_line, other.end_col, self.start, other.end)

    def to_json(self) -> list[int]:
        """The span as `[line, col, end_line, end_col]`."""
        return [self.line, self.col, self.end_line, self.end_col]


NO_SPAN = Span(1, 1, 1, 1, 0, 0, True)


@dataclass(frozen=True)
class SourceFile:
    """A program's text with its display name (a path, or '<string>')."""

    name: str
    text: str
    _line_starts: list[int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        starts = [0]
        starts.extend(m.end() for m in _LINE_BREAK.finditer(self.text))
        object.__setattr__(self, "_line_starts", starts)

    def line_text(self, line: int) -> str:
        """The text of a line, without its line break."""
        if line < 1 or line > len(self._line_starts):
            return ""
        start = self._line_starts[line - 1]
        m = _LINE_BREAK.search(self.text, start)
        return self.text[start:] if m is None else self.text[start:m.start()]

    def lexer_text(self) -> str:
        """The text with each lone "\r" made a "\n": same length and offsets, so a lexer that only
        counts "\n" finds the same lines as this file's line index."""
        return _LONE_CR.sub("\n", self.text) if "\r" in self.text else self.text

    def span(self, start: int, end: int) -> Span:
        """The span of text[start:end]."""
        line, col = self.position(start)
        end_line, end_col = self.position(end)
        return Span(line, col, end_line, end_col, start, end)

    def position(self, offset: int) -> tuple[int, int]:
        """The 1-based (line, column) of a 0-based text offset."""
        i = bisect.bisect_right(self._line_starts, offset) - 1
        return i + 1, offset - self._line_starts[i] + 1

    @property
    def line_count(self) -> int:
        """The number of lines, counting an empty last line after a final line break."""
        return len(self._line_starts)
