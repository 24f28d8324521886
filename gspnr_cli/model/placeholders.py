"""Placeholders in element names: ``<key>`` takes a value, ``<set+k>`` the k-th next value of an
index set (``<battery-1>``: the level below). A name still holding ``<...>`` after substitution
is unresolved (an error named by :class:`~gspnr_cli.model.net_builder.NetBuilder`)."""

from __future__ import annotations

import re

__all__ = ["PLACEHOLDER", "UNRESOLVED", "OutOfRange", "Substitution"]

PLACEHOLDER = re.compile(r"<([A-Za-z0-9_]+)([+-]\d+)?>")
UNRESOLVED = re.compile(r"<[^<>\s]*>")


class OutOfRange(Exception):
    """A ``<set+k>`` placeholder points past the end of its set: the element is left out."""


class Substitution:
    """Replaces ``<key>`` and ``<set+k>`` placeholders in element names."""

    def __init__(self, values: dict[str, str], sets: dict[str, list[str]]):
        self.values = values
        self.sets = sets

    def __call__(self, name: str) -> str:
        if "<" not in name:
            return name
        return PLACEHOLDER.sub(self._replace, name)

    def _replace(self, m: re.Match) -> str:
        key, offset = m.group(1), m.group(2)
        if key not in self.values:
            return m.group(0)  # reported as unresolved afterwards
        if not offset:
            return self.values[key]
        if key not in self.sets:
            return m.group(0)
        values = self.sets[key]
        i = values.index(self.values[key]) + int(offset)
        if not 0 <= i < len(values):
            raise OutOfRange
        return values[i]

