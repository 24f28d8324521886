"""User-facing errors.

Every problem with the user's input is a :class:`GspnrError`: the CLI prints it as one line,
``file:line:col: message``, and exits with code 2. Anything else escaping the core is a bug
(exit code 1).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["GspnrError", "GspnrErrors", "MAX_PATH", "ParameterError", "ParameterText", "Spelled", "literal",
           "option", "options_text", "shorten_path"]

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


def _one_line(text: str) -> str:
    """``text`` as an error line shows it: newlines as spaces, long paths shortened in the middle."""
    return _shorten_paths(text.replace("\n", " "))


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
        return self.where() + _one_line(self.message)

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


@dataclass(frozen=True)
class Spelled:
    """A parameter of a template that the library and the command line spell differently: a
    usage hint with no option of the same name (the command line shows its command).

    Example
    -------
    >>> hint = Spelled("load_net(MISSION, map_path=MAP)", "gspnr compose MISSION --map MAP")
    >>> str(hint), option(hint)
    ('load_net(MISSION, map_path=MAP)', 'gspnr compose MISSION --map MAP')
    """

    library: str
    command_line: str

    def __str__(self) -> str:
        return self.library


def option(parameter: str | Spelled) -> str:
    """A parameter as the command line names it: ``max_states`` is ``--max-states``, a
    :class:`Spelled` phrase its ``command_line`` spelling."""
    if isinstance(parameter, Spelled):
        return parameter.command_line
    return "--" + parameter.replace("_", "-")


class ParameterText(str):
    """A text (a warning, a note) that names parameters: as a ``str`` it names them as Python
    does; :meth:`as_options` as the command line's options (:func:`option`).

    ``template`` has one ``{}`` per parameter, as a :class:`ParameterError`'s. Joining it with
    other text gives a plain ``str``: build the whole text as one template (:func:`literal`).

    Example
    -------
    >>> w = ParameterText("time passes there only with {}", "allow_wait")
    >>> w
    'time passes there only with allow_wait'
    >>> w.as_options(), options_text(w), options_text("plain")
    ('time passes there only with --allow-wait', 'time passes there only with --allow-wait', 'plain')
    """

    template: str
    parameters: tuple[str | Spelled, ...]

    def __new__(cls, template: str, *parameters: str | Spelled) -> "ParameterText":
        text = super().__new__(cls, template.format(*parameters))
        text.template, text.parameters = template, parameters
        return text

    def __getnewargs__(self) -> tuple:  # pickled with its template, not its text
        return (self.template, *self.parameters)

    def as_options(self) -> str:
        """The text with each parameter written as its option."""
        return self.template.format(*map(option, self.parameters))


def options_text(text: str) -> str:
    """``text`` as the command line prints it: a :class:`ParameterText` with its options, any
    other ``str`` as it is."""
    return text.as_options() if isinstance(text, ParameterText) else text


class ParameterError(GspnrError):
    """A setting out of its range or in a combination that cannot work.

    ``template`` has one ``{}`` per name in ``parameters``: the library's message names the
    parameters as Python does (``gamma must be in (0, 1), got 1``); :meth:`as_options` names
    them as the command line's options (``--gamma must be in (0, 1), got 1``). A parameter of
    a file reader (``page``, ``const``) may come with the file's location. A :class:`Spelled`
    parameter is written one way in each.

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

    def __init__(self, template: str, *parameters: str | Spelled, file: str | None = None,
                 line: int | None = None, col: int | None = None):
        super().__init__(template.format(*parameters), file, line, col)
        self.template = template
        self.parameters = parameters

    def __reduce__(self):
        """Pickled (from a worker process) by its template and parameters, not its text (a text
        with braces would not survive a second ``format``); the location travels in ``__dict__``."""
        return type(self), (self.template, *self.parameters), self.__dict__

    def as_options(self) -> str:
        """The message with each parameter written as its option, ``--max-states`` for
        ``max_states``: one line, long paths shortened, as ``str`` gives the library's."""
        return self.where() + _one_line(self.template.format(*map(option, self.parameters)))
