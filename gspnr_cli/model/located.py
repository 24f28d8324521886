"""A parsed input document with the line and column of each of its elements.

:class:`Source` is plain data (the parsers that make one live in :mod:`gspnr_cli.io.source`);
composition keeps it to say where an element was written: ``models/x.yaml:12:7: ...``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gspnr_cli.errors import GspnrError

__all__ = ["Loc", "Source"]

Loc = tuple  # a path of keys and indices into the document


@dataclass
class Source:
    """A parsed input document and where each of its elements stands in the file."""

    name: str  # as the user named it ("-" shows as "<stdin>")
    text: str
    data: Any
    positions: dict[Loc, tuple[int, int]] = field(default_factory=dict)
    syntax: str = "yaml"

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.text.encode("utf-8")).hexdigest()

    @property
    def directory(self) -> Path:
        return Path(".") if self.name == "<stdin>" else Path(self.name).parent

    def where(self, loc: Loc) -> tuple[int | None, int | None]:
        """Line and column of the deepest known element on the path ``loc``."""
        best: tuple[int | None, int | None] = (None, None)
        path: tuple = ()
        node: Any = self.data
        for part in loc:
            candidate = path + (part,)
            if candidate not in self.positions and isinstance(node, list) and isinstance(part, str) \
                    and part in node:
                candidate = path + (node.index(part),)  # a name in a list: `in: [A, B]`
            if candidate in self.positions:
                path = candidate
                best = self.positions[candidate]
                try:
                    node = node[candidate[-1]]
                except (KeyError, IndexError, TypeError):
                    node = None
            # parts the document does not have (pydantic union tags, defaults) are skipped
        if best == (None, None) and () in self.positions:
            best = self.positions[()]
        return best

    def error(self, loc: Loc, message: str) -> GspnrError:
        line, col = self.where(loc)
        return GspnrError(message, self.name, line, col)
