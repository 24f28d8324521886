"""The io layer: the formats of nets and the parsing tools, just above :mod:`gspnr_cli.model`.

Input files become documents and nets (:mod:`~gspnr_cli.io.documents`) with located one-line
errors (:mod:`~gspnr_cli.io.validation`); YAML, TOML and JSON are read with the position of
every element within the input limits (:mod:`~gspnr_cli.io.source`); the net formats
(``net.json``, PNPRO, PNML, GreatSPN ``.net``, the rewards sidecar) are read and written by
their own modules. Nothing here imports a stage above the model.
"""

from __future__ import annotations

from gspnr_cli.io import netjson
from gspnr_cli.io.documents import (CHECKED_LATER, EXECUTION_KIND, RULES_KIND, Document, document_from_source,
                                    load_document, load_net, net_from_documents)
from gspnr_cli.io.validation import say, validation_errors

__all__ = ["CHECKED_LATER", "EXECUTION_KIND", "RULES_KIND", "Document", "document_from_source", "load_document",
           "load_net", "net_from_documents", "netjson", "say", "validation_errors"]
