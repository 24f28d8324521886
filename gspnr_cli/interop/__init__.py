"""Other tools' formats of a solved net: :mod:`~gspnr_cli.interop.jani` (a JANI Markov automaton
with its properties, ``gspnr export --format jani``) and :mod:`~gspnr_cli.interop.storm` (an
independent cross-check with the Storm model checker; needs ``stormpy``).

The package re-exports nothing: import its modules.
"""

__all__: list[str] = []
