"""User-facing errors.

Every problem with the user's input is a :class:`GspnrError`: the CLI prints it as one line,
``file:line:col: message``, and exits with code 2. Anything else escaping the core is a bug
(exit code 1).
"""

from __future__ import annotations

import re

__all__ = ["GspnrError", "GspnrErrors", "MAX_PATH", "ParameterError", "literal", "shorten_path"]

MAX_PATH = 120  # characters of a path in an error line; longer ones keep their two ends
_WORD_BREAK = re.compile(r"([\s'\"()]+)")  # words between these; a path is a word with a '/' or '\\'


def shorten_path(path: str, limit: int = MAX_PATH) -> str:
    """``path`` cut in the middle to ``limit`` characters (its start and its file name kept):
    ``d/d/d/…(3,940 characters)…/d/x.yaml``."""
    if len(path) <= limit:
        return path
    mark = f"…({len(path):,} characters)…"
    keep = max(2, limit - len(mark))
    return path[:keep // 2] + mark + path[len(path) - (keep - keep // 2):]


def _shorten_paths(text: str) -> str:
    """Every path-like word of ``text`` longer than :data:`MAX_PATH`, shortened in the middle."""
    if len(text) <= MAX_PATH or ("/" not in text and "\\" not in text):
        return text
    # one linear split (a regex search for path-like words backtracked: 171 s on 100,000 characters)
    parts = _WORD_BREAK.split(text)
    return "".join(shorten_path(w) if len(w) > MAX_PATH and ("/" in w or "\\" in w) else w for w in parts)


class GspnrError(Exception):
    """An input problem, located in a file when the location is known.

    Every library function raises it (or a subclass) for bad input; anything else is a bug.
    ``message``, ``file``, ``line`` and ``col`` are kept as given; ``str`` is the one line
    ``file:line:col: message`` (as much of the location as is known, long paths shortened in
    the middle, newlines as spaces).

    Example
    -------
    >>> e = GspnrError("rate: must be > 0 (got -1)", "examples/broken.yaml", 9, 5)
    >>> str(e)
    'examples/broken.yaml:9:5: rate: must be > 0 (got -1)'
    >>> e.line, str(GspnrError("no policy given"))
    (9, 'no policy given')
    """

    def __init__(self, message: str, file: str | None = None, line: int | None = None,
                 col: int | None = None):
        super().__init__(message)
        self.message = message
        self.file = file
        self.line = line
        self.col = col

    def where(self) -> str:
        """``file:line:col: `` (as much of it as is known), or ``''``."""
        where = ""
        if self.file:
            where = shorten_path(self.file)
            if self.line:
                where += f":{self.line}"
                if self.col:
                    where += f":{self.col}"
            where += ": "
        return where

    def __str__(self) -> str:
        return self.where() + _shorten_paths(self.message.replace("\n", " "))

    def as_options(self) -> str:
        """The message as the command line prints it: a :class:`ParameterError` names its
        parameters as options; any other error is its ``str``."""
        return str(self)


class GspnrErrors(GspnrError):
    """Several input problems found in one pass (each printed on its own line)."""

    def __init__(self, errors: list[GspnrError]):
        super().__init__(str(errors[0]) if errors else "invalid input")
        self.errors = errors

    def __str__(self) -> str:
        return "\n".join(str(e) for e in self.errors)

    def as_options(self) -> str:
        return "\n".join(e.as_options() for e in self.errors)


def literal(text: str) -> str:
    """``text`` as a literal part of a :class:`ParameterError` template (braces doubled)."""
    return text.replace("{", "{{").replace("}", "}}")


class ParameterError(GspnrError):
    """A setting out of its range or in a combination that cannot work.

    ``template`` has one ``{}`` per name in ``parameters``: the library's message names the
    parameters as Python does (``gamma must be in (0, 1), got 1``); :meth:`as_options` names
    them as the command line's options (``--gamma must be in (0, 1), got 1``). A parameter of
    a file reader (``page``, ``const``) may come with the file's location.

    Example
    -------
    >>> e = ParameterError("{} must be in (0, 1), got 1", "gamma")
    >>> str(e), e.as_options()
    ('gamma must be in (0, 1), got 1', '--gamma must be in (0, 1), got 1')
    >>> ParameterError("more than {} markings", "max_states").as_options()
    'more than --max-states markings'
    >>> isinstance(e, GspnrError)
    True
    """

    def __init__(self, template: str, *parameters: str, file: str | None = None, line: int | None = None,
                 col: int | None = None):
        super().__init__(template.format(*parameters), file, line, col)
        self.template = template
        self.parameters = parameters

    def as_options(self) -> str:
        """The message with each parameter written as its option, ``--max-states`` for ``max_states``."""
        text = self.template.format(*("--" + p.replace("_", "-") for p in self.parameters))
        return self.where() + (_shorten_paths(text.replace("\n", " ")) if self.file else text)
