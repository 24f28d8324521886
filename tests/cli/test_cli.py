"""The `gspnr` command line: help, version, validate, compose/info round trips, pipes, exit
codes, schema freshness and atomic writes."""

from __future__ import annotations

import json
import os

import pytest
import typer
from typer.testing import CliRunner

from gspnr_cli import __version__
from gspnr_cli.cli import app
from gspnr_cli.io import files as files_mod
from gspnr_cli.cli.schemas import schema_texts

from conftest import ROOT, run_gspnr

MODELS = sorted(p for p in (ROOT / "models").glob("*.yaml")  # nets and missions, not policy rules
                if "\nkind: policy-rules" not in p.read_text(encoding="utf-8"))
MAPS = sorted((ROOT / "maps").glob("*.yaml"))
COMMANDS = ["validate", "compose", "import", "info", "render", "schema", "solve", "policy", "simulate", "evaluate",
            "execute", "mock-robots", "report", "export", "sweep"]
runner = CliRunner()


gspnr = run_gspnr  # the real program in a child process (for pipes)


def one_error_line(r) -> str:
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: "), lines[0]
    return lines[0]


# --- version and help --------------------------------------------------------------------------

def test_version():
    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0 and r.stdout.strip() == f"gspnr {__version__}"


def test_every_command_is_registered():
    names = set(typer.main.get_command(app).commands)
    assert names == set(COMMANDS)


@pytest.mark.parametrize("cmd", [[], *([c] for c in COMMANDS)], ids=["gspnr", *COMMANDS])
def test_help(cmd):
    r = runner.invoke(app, [*cmd, "--help"])
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith("Usage: ") and ("--help" in r.stdout)
    if cmd:
        assert f" {cmd[0]} " in r.stdout.splitlines()[0]


# --- validate ----------------------------------------------------------------------------------

@pytest.mark.parametrize("path", MODELS + MAPS, ids=[f"{p.parent.name}/{p.stem}" for p in MODELS + MAPS])
def test_validate_each_example(path):
    r = runner.invoke(app, ["validate", str(path)])
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith(f"ok: {path}")


def test_validate_all_examples_json():
    r = runner.invoke(app, ["validate", *map(str, MODELS + MAPS), "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["ok"] is True and len(out["files"]) == len(MODELS) + len(MAPS)
    by_file = {f["file"]: f for f in out["files"]}
    for m in MODELS:
        entry = by_file[str(m)]
        assert entry["ok"] is True and entry["kind"] in ("mission", "net")
        assert entry["net_id"].startswith("sha256:") and entry["places"] > 0 and entry["transitions"] > 0
    for m in MAPS:
        entry = by_file[str(m)]
        assert {k: entry[k] for k in ("file", "kind", "ok")} == {"file": str(m), "kind": "map", "ok": True}
        assert entry["nodes"] >= 3 and entry["edges"] >= 4
    sf = by_file[str(ROOT / "maps/solar_farm.yaml")]
    assert (sf["nodes"], sf["edges"]) == (5, 8)  # four two-way edges: eight directed ones
    assert by_file[str(ROOT / "models/solar_farm.yaml")]["places"] == 82  # counted in test_compose.py


def test_validate_bad_file_json(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("kind: net\nplaces: [A]\ntransitions:\n  - {name: T, kind: teleport}\n", encoding="utf-8")
    r = runner.invoke(app, ["validate", str(bad), str(MODELS[0]), "--json"])
    assert r.exit_code == 2
    out = json.loads(r.stdout)
    assert out["ok"] is False
    entries = {f["file"]: f for f in out["files"]}
    assert entries[str(bad)]["ok"] is False and entries[str(bad)]["errors"]
    assert entries[str(MODELS[0])]["ok"] is True
    assert r.stderr.startswith(f"error: {bad}:")


# --- compose and info --------------------------------------------------------------------------

@pytest.mark.parametrize("model", MODELS, ids=[m.stem for m in MODELS])
def test_compose_then_info_matches(tmp_path, model):
    out = tmp_path / "net.json"
    r = runner.invoke(app, ["compose", str(model), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert r.stdout == "" and r.stderr.startswith(f"wrote {out}: ")
    from_file = json.loads(runner.invoke(app, ["info", str(out), "--json"]).stdout)
    from_model = json.loads(runner.invoke(app, ["info", str(model), "--json"]).stdout)
    assert from_file == from_model
    assert from_file["places"] > 0


def test_compose_json_summary(tmp_path):
    out = tmp_path / "net.json"
    r = runner.invoke(app, ["compose", str(ROOT / "models/navigation.yaml"), "-o", str(out), "--json"])
    assert r.exit_code == 0
    s = json.loads(r.stdout)
    assert s == {"output": str(out), "net_id": json.loads(out.read_text())["net_id"], "places": 7,
                 "transitions": 8}


def test_compose_json_needs_output_file():
    for args in (["--json"], ["--json", "-o", "-"]):
        r = runner.invoke(app, ["compose", str(ROOT / "models/navigation.yaml"), *args])
        assert r.exit_code == 2
        assert "-o FILE" in one_error_line(r) and r.stdout == ""


def test_compose_to_stdout_is_the_net_json(tmp_path):
    r = runner.invoke(app, ["compose", str(ROOT / "models/navigation.yaml")])
    assert r.exit_code == 0
    out = tmp_path / "net.json"
    runner.invoke(app, ["compose", str(ROOT / "models/navigation.yaml"), "-o", str(out)])
    assert r.stdout == out.read_text(encoding="utf-8")
    assert json.loads(r.stdout)["format"] == "gspnr-net/1"


def test_info_reads_stdin():
    text = (ROOT / "models/navigation_manual.yaml").read_text(encoding="utf-8")
    r = runner.invoke(app, ["info", "-", "--json"], input=text)
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["places"] == 7


def test_pipe_compose_into_info():
    composed = gspnr("compose", "models/navigation.yaml", "-o", "-")
    assert composed.returncode == 0, composed.stderr
    info = gspnr("info", "-", "--json", input=composed.stdout)
    assert info.returncode == 0, info.stderr
    direct = gspnr("info", "models/navigation.yaml", "--json")
    assert json.loads(info.stdout) == json.loads(direct.stdout)
    assert json.loads(info.stdout)["net_id"] == json.loads(composed.stdout)["net_id"]


def test_pipe_compose_into_render():
    composed = gspnr("compose", "models/cleaning.yaml", "-o", "-")
    drawn = gspnr("render", "-", "-o", "-", input=composed.stdout)
    assert drawn.returncode == 0, drawn.stderr
    assert drawn.stdout.startswith('digraph "cleaning"') and '"t:Vacuum_L1"' in drawn.stdout


# --- exit codes --------------------------------------------------------------------------------

def test_exit_codes(tmp_path):
    ok = runner.invoke(app, ["info", str(ROOT / "models/navigation.yaml")])
    assert ok.exit_code == 0
    missing = runner.invoke(app, ["info", str(tmp_path / "nope.yaml")])
    assert missing.exit_code == 2 and "no such file" in one_error_line(missing)
    bad = tmp_path / "bad.yaml"
    bad.write_text("kind: net\nplaces: [A\n", encoding="utf-8")
    for cmd in ("validate", "compose", "info", "render"):
        r = runner.invoke(app, [cmd, str(bad)])
        assert r.exit_code == 2, (cmd, r.output)
        assert r.stderr.startswith(f"error: {bad}:"), (cmd, r.stderr)
    usage = runner.invoke(app, ["info", str(ROOT / "models/navigation.yaml"), "--no-such-option"])
    assert usage.exit_code == 2
    assert runner.invoke(app, ["no-such-command"]).exit_code == 2
    assert runner.invoke(app, ["info"]).exit_code == 2  # missing argument


def test_a_map_alone_is_bad_input():
    r = runner.invoke(app, ["info", str(ROOT / "maps/three_rooms.yaml")])
    assert r.exit_code == 2 and "this is a map" in one_error_line(r)


def test_internal_errors_exit_1(monkeypatch):
    import gspnr_cli.model.analysis as analysis

    def boom(net):
        raise ZeroDivisionError("oops")

    monkeypatch.setattr(analysis, "summary", boom)
    monkeypatch.delenv("GSPNR_DEBUG", raising=False)
    r = runner.invoke(app, ["info", str(ROOT / "models/navigation.yaml")])
    assert r.exit_code == 1
    assert r.stderr.strip() == "internal error: ZeroDivisionError: oops (set GSPNR_DEBUG=1 for a traceback)"


# --- schemas -----------------------------------------------------------------------------------

def test_committed_schemas_are_fresh():
    texts = schema_texts()
    committed = {p.name: p.read_text(encoding="utf-8") for p in (ROOT / "schemas").glob("*.json")}
    assert set(committed) == set(texts), "schemas/ holds other files than gspnr writes"
    stale = [name for name, text in texts.items() if committed[name] != text]
    assert not stale, f"stale schemas {stale}: run .venv/bin/gspnr schema -o schemas"


def test_schema_check_command(monkeypatch):
    monkeypatch.chdir(ROOT)
    r = runner.invoke(app, ["schema", "--check", "-o", "schemas"])
    assert r.exit_code == 0, r.output
    assert "up to date" in r.stderr


def test_schema_check_detects_stale_files(tmp_path):
    r = runner.invoke(app, ["schema", "-o", str(tmp_path)])
    assert r.exit_code == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(schema_texts())
    assert runner.invoke(app, ["schema", "--check", "-o", str(tmp_path)]).exit_code == 0
    (tmp_path / "map.schema.json").write_text("{}\n", encoding="utf-8")
    r = runner.invoke(app, ["schema", "--check", "-o", str(tmp_path)])
    assert r.exit_code == 2 and "map.schema.json" in one_error_line(r)
    assert (tmp_path / "map.schema.json").read_text() == "{}\n"  # --check writes nothing


# --- atomic writes -----------------------------------------------------------------------------

NAV = str(ROOT / "models/navigation.yaml")


def test_output_under_a_file(tmp_path):
    blocker = tmp_path / "afile"
    blocker.write_text("keep me", encoding="utf-8")
    for out, cmd in ((blocker / "net.json", "compose"), (blocker / "sub" / "net.dot", "render")):
        r = runner.invoke(app, [cmd, NAV, "-o", str(out)])
        assert r.exit_code == 2, r.output
        assert "is a file, not a directory" in one_error_line(r)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]
    assert blocker.read_text(encoding="utf-8") == "keep me"


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="running as root: a read-only directory is still writable")
def test_output_into_read_only_directory(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        r = runner.invoke(app, ["compose", NAV, "-o", str(ro / "net.json")])
        assert r.exit_code == 2
        assert "cannot write" in one_error_line(r)
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)


def test_output_is_a_directory(tmp_path):
    r = runner.invoke(app, ["compose", NAV, "-o", str(tmp_path)])
    assert r.exit_code == 2 and "is a directory" in one_error_line(r)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("fail_at", ["fsync", "replace"])
def test_failed_write_leaves_no_partial_file(monkeypatch, tmp_path, fail_at):
    out = tmp_path / "net.json"
    out.write_text("previous content\n", encoding="utf-8")

    def fail(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files_mod.os, fail_at, fail)
    r = runner.invoke(app, ["compose", NAV, "-o", str(out)])
    assert r.exit_code == 2
    assert one_error_line(r) == f"error: {out}: cannot write: No space left on device"
    assert [p.name for p in tmp_path.iterdir()] == ["net.json"]  # no temporary file left behind
    assert out.read_text(encoding="utf-8") == "previous content\n"  # the old file is untouched


def test_successful_write_replaces_the_file(tmp_path):
    out = tmp_path / "net.json"
    out.write_text("old\n", encoding="utf-8")
    assert runner.invoke(app, ["compose", NAV, "-o", str(out)]).exit_code == 0
    assert json.loads(out.read_text(encoding="utf-8"))["format"] == "gspnr-net/1"
    assert [p.name for p in tmp_path.iterdir()] == ["net.json"]


@pytest.mark.parametrize("sub", ["show", "query"])
def test_policy_subcommand_help(sub):
    r = runner.invoke(app, ["policy", sub, "--help"])
    assert r.exit_code == 0, r.output
    assert f"policy {sub}" in r.stdout.splitlines()[0]


def test_validate_checks_a_rules_file_against_the_net_given_with_it():
    mission, rules = ROOT / "models/solar_farm.yaml", ROOT / "models/solar_farm_handcrafted.yaml"
    r = runner.invoke(app, ["validate", str(mission), str(rules), "--json"])
    assert r.exit_code == 0, r.output
    by_file = {f["file"]: f for f in json.loads(r.stdout)["files"]}
    assert by_file[str(rules)] == {"file": str(rules), "kind": "policy-rules", "ok": True, "net": str(mission),
                                   "rules": 19, "fallback": "error"}
    r = gspnr("validate", str(rules))  # alone: nothing to check its patterns against
    assert r.returncode == 2 and "give exactly one net or mission" in one_error_line(r)
    r = gspnr("compose", str(rules))
    assert r.returncode == 2 and "policy-rules file, not a net" in one_error_line(r)
