"""``gspnr import``: a GreatSPN project or a PNML file as a :class:`Net`, the format told by the
file's root element (``<project>``: :mod:`gspnr_cli.io.pnpro`; ``<pnml>``: :mod:`gspnr_cli.io.pnml`)."""

from __future__ import annotations

from typing import Mapping

from gspnr_cli.errors import ParameterError, literal
from gspnr_cli.io.pnml import from_pnml
from gspnr_cli.io.pnpro import from_pnpro
from gspnr_cli.io.xml import XmlFile, read_xml
from gspnr_cli.model.net import Net

__all__ = ["import_net", "import_xml"]


def import_net(path: str, page: str | None = None,
               constants: Mapping[str, str | float] | None = None) -> Net:
    """A GreatSPN project or PNML file as a :class:`Net` (the format is told by the root element);
    a GreatSPN ``.net``/``.def`` pair (by suffix, or a file starting with ``|0|``):
    :mod:`gspnr_cli.io.greatspn_net`."""
    from gspnr_cli.io import greatspn_net

    if path != "-" and (greatspn_net.is_greatspn_path(path) or greatspn_net.looks_like_net(path)):
        if page is not None:
            raise ParameterError("{} " + literal(f"{page}: a GreatSPN .net file holds one net (no pages)"), "page",
                                 file=path)
        return greatspn_net.import_greatspn(path, constants)
    return import_xml(read_xml(path), page, constants)[0]


def import_xml(xml: XmlFile, page: str | None = None,
               constants: Mapping[str, str | float] | None = None) -> tuple[Net, str]:
    """``(net, kind)`` of a parsed XML file, kind ``pnpro`` or ``pnml``."""
    tag = xml.root.tag
    if tag == "project":
        return from_pnpro(xml, page, constants), "pnpro"
    if tag == "pnml":
        return from_pnml(xml, page, constants), "pnml"
    raise xml.error(xml.root, f"not a GreatSPN project or a PNML file: the root element is <{tag}>, "
                              f"expected <project> (.PNPRO) or <pnml>")


# --- values: numbers and expressions over constants ---------------------------------------------
