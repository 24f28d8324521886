"""Where each element of a parsed document sits: the ``path -> (line, column)`` map of a
:class:`~gspnr_cli.model.located.Source` and the line and column of a character offset."""

from __future__ import annotations

from typing import Any

from gspnr_cli.model.located import Loc

__all__ = ["Positions", "line_col"]


class Positions(dict):
    """``path -> (line, column)``, where the paths through a YAML alias (or a merge key) lead to
    the aliased element: ``("b", "x")`` under ``b: *a`` is ``("a", "x")``. So each node's
    positions are recorded once however often it is referenced (:func:`walk_yaml`)."""

    def __init__(self, *args: Any):
        super().__init__(*args)
        self.links: dict[Loc, Loc] = {}  # path of a reference -> path where the node was walked

    def _resolve(self, path: Loc) -> Loc | None:
        links = self.links
        if links:
            for k in range(len(path) - 1, 0, -1):
                target = links.get(path[:k])
                if target is not None:  # a walked path never passes through a reference
                    return target + path[k:]
        return None

    def __contains__(self, path: object) -> bool:
        if dict.__contains__(self, path):
            return True
        resolved = self._resolve(path) if isinstance(path, tuple) else None
        return resolved is not None and dict.__contains__(self, resolved)

    def __getitem__(self, path: Loc) -> tuple[int, int]:
        try:
            return dict.__getitem__(self, path)
        except KeyError:
            resolved = self._resolve(path) if isinstance(path, tuple) else None
            if resolved is None:
                raise
            return dict.__getitem__(self, resolved)

    def get(self, path: Loc, default: Any = None) -> Any:
        try:
            return self[path]
        except KeyError:
            return default


def line_col(text: str, offset: int) -> tuple[int, int]:
    line_start = text.rfind("\n", 0, offset) + 1
    return text.count("\n", 0, line_start) + 1, offset - line_start + 1
