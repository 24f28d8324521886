"""JSON Schemas of the file formats, generated from the pydantic models (``gspnr schema``)."""

from __future__ import annotations

import json

from gspnr_cli.execution.config import ExecutionFile
from gspnr_cli.io.netjson import NetJson
from gspnr_cli.control.planner_file import PlannerFile
from gspnr_cli.control.rules_file import RulesFile
from gspnr_cli.model.spec import MapFile, MissionFile, NetFile

SCHEMAS = {
    "net.schema.json": (NetFile, "gspnr hand-written net"),
    "map.schema.json": (MapFile, "gspnr topological map"),
    "mission.schema.json": (MissionFile, "gspnr mission model"),
    "net-json.schema.json": (NetJson, "gspnr net.json artifact (gspnr-net/1)"),
    "rules.schema.json": (RulesFile, "gspnr handcrafted policy rules (kind: policy-rules)"),
    "planner.schema.json": (PlannerFile, "gspnr online planner (kind: planner)"),
    "execution.schema.json": (ExecutionFile, "gspnr execution config (kind: execution)"),
}


def schema_texts() -> dict[str, str]:
    """File name -> schema text (deterministic)."""
    out = {}
    for name, (model, title) in SCHEMAS.items():
        s = model.model_json_schema(by_alias=True)
        s["title"] = title
        s["$schema"] = "https://json-schema.org/draft/2020-12/schema"
        out[name] = json.dumps(s, indent=2, sort_keys=True) + "\n"
    return out
