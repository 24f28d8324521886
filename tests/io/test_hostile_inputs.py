"""Hostile inputs: bounded time and memory, and one located error line each (docs/limits.md).

Every input is read under a size limit, and every document is checked for its nesting depth,
its number of elements and the elements its YAML aliases add, before it is turned into
Python data. Going over a limit prints exactly one line, ``error: <file>[:<line>:<col>]:
... over the limit of ... (set GSPNR_... to raise it)``, and exits with code 2: never a
traceback, a ``MemoryError`` or a ``RecursionError``.

Most cases run the CLI in-process (``CliRunner``, as tests/cli/test_errors.py); the ones that
used to take minutes or gigabytes run ``python -m gspnr_cli`` in a subprocess under a
2 GiB address-space limit and a 60 s timeout, so a regression fails instead of hanging.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import pytest


from conftest import ROOT, invoke

LOCATED = re.compile(r"^error: (?P<file>.+?):(?P<line>\d+):(?P<col>\d+): (?P<msg>.+)$")
LIMIT_VARS = ("GSPNR_MAX_INPUT_BYTES", "GSPNR_MAX_DEPTH", "GSPNR_MAX_NODES", "GSPNR_MAX_ALIAS_NODES")
MiB = 1024 * 1024


def doc(text: str) -> str:
    return textwrap.dedent(text).lstrip("\n")


NET = doc("""
    kind: net
    places:
      - {name: A, tokens: 1}
      - B
    transitions:
      - {name: Go, kind: action, in: [A], out: [B]}
      - {name: Back, kind: timed, rate: 2, in: [B], out: [A]}
    """)


@pytest.fixture
def gspnr(tmp_path, monkeypatch):
    """Run the CLI in ``tmp_path`` with the default limits (whatever the environment says)."""
    monkeypatch.chdir(tmp_path)
    for var in LIMIT_VARS:
        monkeypatch.delenv(var, raising=False)
    return invoke


def _limited() -> None:  # in the child, before exec
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))


def run_bounded(args: list[str], cwd: Path, input: bytes | None = None) -> tuple[int, str, str, float]:
    """``python -m gspnr_cli ARGS`` with at most 2 GiB of address space and 60 s."""
    pytest.importorskip("resource")
    env = {k: v for k, v in os.environ.items() if k not in LIMIT_VARS and k != "GSPNR_DEBUG"}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = "1"  # thread pools reserve address space
    start = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "gspnr_cli", *args], cwd=cwd, input=input,
                       capture_output=True, env=env, timeout=60, preexec_fn=_limited, check=False)
    return p.returncode, p.stdout.decode(), p.stderr.decode(errors="replace"), time.monotonic() - start


def one_error(code: int, stdout: str, stderr: str, file: str, where: tuple[int, int] | None,
              *fragments: str) -> str:
    """Exit 2, nothing on stdout, and exactly one ``error:`` line naming ``file`` (at ``where``:
    line and column, or no position) and containing every fragment; returns the message."""
    assert "Traceback" not in stdout + stderr, stderr
    assert "internal error" not in stderr and "MemoryError" not in stderr and "RecursionError" not in stderr
    assert code == 2, stderr
    assert stdout == ""
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    (line,) = lines
    assert line.startswith("error: "), line
    if where is None:
        assert line.startswith(f"error: {file}: "), line
        message = line[len(f"error: {file}: "):]
    else:
        m = LOCATED.match(line)
        assert m, line
        assert (m["file"], int(m["line"]), int(m["col"])) == (file, *where), line
        message = m["msg"]
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {line!r}"
    return message


def limit_error(r, file: str, where: tuple[int, int] | None, var: str, *fragments: str) -> str:
    return one_error(r.exit_code, r.stdout, r.stderr, file, where, "over the limit of",
                     f"(set {var} to raise it)", *fragments)


# --- YAML aliases ----------------------------------------------------------------------------

def alias_bomb() -> str:
    """~500 bytes, 9 levels of 9 references to the level before: 9**9 = 387,420,489 scalars."""
    lines = ["kind: net", "a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 9):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    lines.append("places: *a8")
    return "\n".join(lines) + "\n"


def test_alias_bomb(tmp_path):
    """It used to run 53 s, reach 3.9 GB and die with MemoryError; now it is refused at the
    alias that takes the expansion past 1,000,000 nodes (the first '*a5', on line 8)."""
    (tmp_path / "bomb.yaml").write_text(alias_bomb())
    assert len(alias_bomb()) < 600
    code, out, err, seconds = run_bounded(["validate", "bomb.yaml"], tmp_path)
    message = one_error(code, out, err, "bomb.yaml", (8, 10), "alias '*a5' adds 597,871 nodes",
                        "over the limit of 1,000,000 nodes added by aliases",
                        "(set GSPNR_MAX_ALIAS_NODES to raise it)")
    assert "1,270,459 added by aliases in all" in message
    assert seconds < 30


def test_alias_bomb_in_process_and_raised_limit(gspnr, tmp_path, monkeypatch):
    (tmp_path / "bomb.yaml").write_text(alias_bomb())
    limit_error(gspnr("validate", "bomb.yaml"), "bomb.yaml", (8, 10), "GSPNR_MAX_ALIAS_NODES")
    monkeypatch.setenv("GSPNR_MAX_ALIAS_NODES", "7000000")  # one level further: '*a6' on line 9
    limit_error(gspnr("validate", "bomb.yaml"), "bomb.yaml", (9, 10), "GSPNR_MAX_ALIAS_NODES",
                "alias '*a6' adds 5,380,840 nodes")


def test_aliases_within_the_limit_are_read_once(gspnr, tmp_path):
    """Shared subtrees keep their positions: an error inside an aliased mapping is reported
    where the anchor wrote it, as before (the positions are recorded once, not per use)."""
    (tmp_path / "net.yaml").write_text(doc("""
        kind: net
        places: [A, B]
        transitions:
          - &t {name: Go, kind: timed, rate: 1, in: [A], out: [B, C]}
        """))
    r = gspnr("validate", "net.yaml")
    one_error(r.exit_code, r.stdout, r.stderr, "net.yaml", (4, 59), "transition 'Go': unknown place 'C'")


def test_alias_chain_deeper_than_the_limit(gspnr, tmp_path):
    """Each level two deep as written, 150 deep as data: refused at the alias that goes past."""
    lines = ["kind: net", "l0: &l0 [x]"] + [f"l{i}: &l{i} [*l{i - 1}]" for i in range(1, 150)]
    (tmp_path / "chain.yaml").write_text("\n".join(lines) + "\n")
    limit_error(gspnr("validate", "chain.yaml"), "chain.yaml", (101, 12), "GSPNR_MAX_DEPTH",
                "nesting is too deep (alias '*l98' brings 99 levels)", "100 levels")


def test_recursive_alias(gspnr, tmp_path):
    """An alias inside the collection it names: refused at the alias (no RecursionError)."""
    (tmp_path / "loop.yaml").write_text("kind: net\nplaces: &p [A, *p]\n")
    r = gspnr("validate", "loop.yaml")
    one_error(r.exit_code, r.stdout, r.stderr, "loop.yaml", (2, 16), "alias '*p' is inside the collection it names")


# --- nesting depth ---------------------------------------------------------------------------

DEEP = 100_000


@pytest.mark.parametrize("name, text, where", [
    ("flow.yaml", "kind: net\nplaces: " + "[" * DEEP + "]" * DEEP + "\n", (2, 108)),
    ("flowmap.yaml", "kind: net\nplaces: " + "{a: " * DEEP + "1" + "}" * DEEP + "\n", (2, 405)),
], ids=["sequences", "mappings"])
def test_deep_yaml_flow(gspnr, tmp_path, name, text, where):
    """100,000 nested flow collections: the root mapping is level 1, so the 100th bracket is
    level 101 (it used to end in RecursionError, exit 1)."""
    (tmp_path / name).write_text(text)
    limit_error(gspnr("validate", name), name, where, "GSPNR_MAX_DEPTH", "nesting is too deep", "100 levels")


def test_deep_yaml_block(gspnr, tmp_path):
    """Block collections, indented: line 102 opens level 101."""
    lines = ["kind: net", "places:"] + ["  " * (d + 1) + "-" for d in range(1000)] + ["x"]
    (tmp_path / "block.yaml").write_text("\n".join(lines) + "\n")
    limit_error(gspnr("validate", "block.yaml"), "block.yaml", (102, 201), "GSPNR_MAX_DEPTH",
                "nesting is too deep")
    (tmp_path / "compact.yaml").write_text("kind: net\nplaces:\n  - " + "- " * DEEP + "x\n")
    limit_error(gspnr("validate", "compact.yaml"), "compact.yaml", (3, 201), "GSPNR_MAX_DEPTH")


def test_deep_json(gspnr, tmp_path):
    """Checked by a linear scan before json.loads (strings skipped: their brackets do not count)."""
    text = '{"kind": "net", "name": "[[[[{{{{", "places": ' + "[" * DEEP + "]" * DEEP + "}\n"
    (tmp_path / "deep.json").write_text(text)
    limit_error(gspnr("validate", "deep.json"), "deep.json", (1, 146), "GSPNR_MAX_DEPTH", "nesting is too deep")


@pytest.mark.parametrize("text, where", [
    ('kind = "net"\nplaces = ' + "[" * DEEP + "]" * DEEP + "\n", (2, 109)),
    ('kind = "net"\nplaces = ' + "{ a = " * DEEP + "1" + " }" * DEEP + "\n", (2, 604)),
    ('kind = "net"\n' + ".".join(["a"] * DEEP) + " = 1\n", (2, 201)),
    ('kind = "net"\n[' + ".".join(["t"] * DEEP) + "]\n", (2, 199)),
], ids=["arrays", "inline-tables", "dotted-key", "table-header"])
def test_deep_toml(gspnr, tmp_path, text, where):
    """Arrays, inline tables, and the tables of dotted keys and headers all count."""
    (tmp_path / "deep.toml").write_text(text)
    limit_error(gspnr("validate", "deep.toml"), "deep.toml", where, "GSPNR_MAX_DEPTH", "nesting is too deep")


@pytest.mark.parametrize("name, text", [
    ("ok.yaml", "kind: net\nplaces: " + "[" * 99 + "]" * 99 + "\n"),
    ("ok.json", '{"kind": "net", "places": ' + "[" * 99 + "]" * 99 + "}\n"),
    ("ok.toml", 'kind = "net"\nplaces = ' + "[" * 99 + "]" * 99 + "\n"),
], ids=["yaml", "json", "toml"])
def test_depth_at_the_limit_is_read(gspnr, tmp_path, monkeypatch, name, text):
    """100 levels are read (and refused for what they say, not for their depth); a raised
    limit reads deeper."""
    (tmp_path / name).write_text(text)
    r = gspnr("validate", name)
    assert r.exit_code == 2 and "GSPNR_MAX_DEPTH" not in r.stderr and "internal error" not in r.stderr
    (tmp_path / name).write_text(text.replace("[" * 99, "[" * 150).replace("]" * 99, "]" * 150))
    assert "GSPNR_MAX_DEPTH" in gspnr("validate", name).stderr
    monkeypatch.setenv("GSPNR_MAX_DEPTH", "200")
    r = gspnr("validate", name)
    assert r.exit_code == 2 and "GSPNR_MAX_DEPTH" not in r.stderr and "internal error" not in r.stderr


# --- input size ------------------------------------------------------------------------------

def test_too_large_file(gspnr, tmp_path):
    """Refused by its size before it is read (a sparse file: instant, and no disk space)."""
    with (tmp_path / "huge.yaml").open("wb") as f:
        f.truncate(64 * MiB + 1)
    r = gspnr("validate", "huge.yaml")
    limit_error(r, "huge.yaml", None, "GSPNR_MAX_INPUT_BYTES", "file is 64 MiB (67,108,865 bytes)",
                "over the limit of 64 MiB (67,108,864 bytes) per input")


def test_input_size_limit_from_the_environment(gspnr, tmp_path, monkeypatch):
    (tmp_path / "net.yaml").write_text(NET + "# padding\n" * 100)
    size = (tmp_path / "net.yaml").stat().st_size
    monkeypatch.setenv("GSPNR_MAX_INPUT_BYTES", "1000")
    limit_error(gspnr("validate", "net.yaml"), "net.yaml", None, "GSPNR_MAX_INPUT_BYTES",
                f"file is {size:,} bytes", "over the limit of 1,000 bytes per input")
    monkeypatch.setenv("GSPNR_MAX_INPUT_BYTES", str(size))
    r = gspnr("validate", "net.yaml")
    assert r.exit_code == 0, r.stderr


def test_bad_limit_value(gspnr, tmp_path, monkeypatch):
    (tmp_path / "net.yaml").write_text(NET)
    monkeypatch.setenv("GSPNR_MAX_DEPTH", "deep")
    r = gspnr("validate", "net.yaml")
    assert r.exit_code == 2 and r.stdout == ""
    assert r.stderr.splitlines() == [("error: environment variable GSPNR_MAX_DEPTH must be a positive "
                                      "whole number (got 'deep'; the default is 100)")]


def test_stdin_over_the_limit(gspnr, monkeypatch):
    """Reading stops one byte past the limit; stdin has no size to check first."""
    monkeypatch.setenv("GSPNR_MAX_INPUT_BYTES", "1000")
    r = gspnr("validate", "-", input=NET + "# padding\n" * 100)
    limit_error(r, "<stdin>", None, "GSPNR_MAX_INPUT_BYTES", "standard input is too long",
                "over the limit of 1,000 bytes per input")
    r = gspnr("validate", "-", input=NET)
    assert r.exit_code == 0, r.stderr


def test_stdin_over_the_default_limit(tmp_path):
    """64 MiB and one byte through a pipe, with the default limit, in a bounded process."""
    data = NET.encode() + b"#" * (64 * MiB + 1 - len(NET))
    code, out, err, _ = run_bounded(["validate", "-"], tmp_path, input=data)
    one_error(code, out, err, "<stdin>", None, "standard input is too long",
              "over the limit of 64 MiB (67,108,864 bytes) per input", "(set GSPNR_MAX_INPUT_BYTES to raise it)")


# --- element count ---------------------------------------------------------------------------

@pytest.mark.parametrize("name, line, where", [
    ("many.yaml", "  - {{name: P{i}, tokens: 1}}", (202, 5)),
    ("many.toml", '  {{ name = "P{i}", tokens = 1 }},', (202, 3)),
    ("many.json", '  {{"name": "P{i}", "tokens": 1}},', (202, 3)),
], ids=["yaml", "toml", "json"])
def test_too_many_elements(gspnr, tmp_path, monkeypatch, name, line, where):
    """With the limit lowered to 1,000 elements: 5 per place (the mapping, 2 keys, 2 values),
    so the 200th place (line 202) is the one that goes past."""
    head, tail = {"yaml": ("kind: net\nplaces:\n", ""),
                  "toml": ('kind = "net"\nplaces = [\n', "]\n"),
                  "json": ('{"kind": "net",\n"places": [\n', '  "last"]}\n')}[name.split(".")[1]]
    text = head + "\n".join(line.format(i=i) for i in range(400)) + "\n" + tail
    (tmp_path / name).write_text(text)
    monkeypatch.setenv("GSPNR_MAX_NODES", "1000")
    limit_error(gspnr("validate", name), name, where, "GSPNR_MAX_NODES", "too many elements in one document",
                "over the limit of 1,000 elements")


def test_fifty_megabytes_of_places(tmp_path):
    """The issue's 50 MB file of 1.6 million places (8 million elements) used to reach 3.8 GB,
    print MemoryError and hang: now refused at the 2,000,000th element, within 2 GiB."""
    with (tmp_path / "big.yaml").open("w") as f:
        f.write("kind: net\nplaces:\n")
        for start in range(0, 1_600_000, 100_000):
            f.write("".join(f"  - {{name: P{i}, tokens: 1}}\n" for i in range(start, start + 100_000)))
    assert (tmp_path / "big.yaml").stat().st_size > 50_000_000
    code, out, err, seconds = run_bounded(["validate", "big.yaml"], tmp_path)
    one_error(code, out, err, "big.yaml", (400002, 5), "too many elements in one document",
              "over the limit of 2,000,000 elements", "(set GSPNR_MAX_NODES to raise it)")
    assert seconds < 40


# --- YAML 1.2 floats -------------------------------------------------------------------------

# (1e308 itself is a float, but too large a rate: sums of such rates overflow; compose refuses it)
@pytest.mark.parametrize("written, value", [("1e-3", 0.001), ("1e150", 1e150), ("2.5E+2", 250.0),
                                            (".5e1", 5.0)])
def test_exponent_floats_are_numbers(gspnr, tmp_path, written, value):
    """YAML 1.1 reads `1e-3` (no dot) as a string: these are YAML 1.2 floats, as in TOML."""
    (tmp_path / "net.yaml").write_text(NET.replace("rate: 2", f"rate: {written}"))
    r = gspnr("compose", "net.yaml", "-o", "out.json")
    assert r.exit_code == 0, r.stderr
    back = next(t for t in json.loads((tmp_path / "out.json").read_text())["transitions"] if t["name"] == "Back")
    assert back["rate"] == value and isinstance(back["rate"], float)


def test_exponent_floats_are_checked_as_numbers(gspnr, tmp_path):
    (tmp_path / "net.yaml").write_text(NET.replace("rate: 2", "rate: -1e-3"))
    r = gspnr("validate", "net.yaml")
    one_error(r.exit_code, r.stdout, r.stderr, "net.yaml", (7, 31), "transition 'Back': rate: must be > 0")
    (tmp_path / "net.yaml").write_text(NET.replace("rate: 2", "rate: 1e999"))  # inf: refused as such
    r = gspnr("validate", "net.yaml")
    assert r.exit_code == 2 and "not a string" not in r.stderr and "Traceback" not in r.stderr


def test_ints_stay_ints(gspnr, tmp_path):
    (tmp_path / "net.yaml").write_text(NET.replace("tokens: 1", "tokens: 1_0").replace("rate: 2", "rate: 1e3"))
    r = gspnr("compose", "net.yaml", "-o", "out.json")
    assert r.exit_code == 0, r.stderr
    net = json.loads((tmp_path / "out.json").read_text())
    assert net["initial_marking"] == {"A": 10}
    assert [t["rate"] for t in net["transitions"] if t["name"] == "Back"] == [1000.0]


# --- ordinary files: positions as before -----------------------------------------------------

MAP = doc("""
    kind: map
    nodes: [L1, L2, L3]
    edges:
      - {from: L1, to: L2, duration: 10, two_way: true}
      - {from: L1, to: L3, duration: 20}
    """)

SHARED = doc("""
    kind: mission
    map: map.yaml
    templates:
      nav:
        per: edge
        places: &pl ["<from>", "Nav<from><to>", "<to>"]
        transitions: &tr
          - {name: "Go<from><to>", kind: action, in: ["<from>"], out: ["Nav<from><to>"]}
          - {name: "At<from><to>", kind: timed, rate: 1, in: ["Nav<from><to>"], out: ["<to>"]}
      work:
        per: node
        places: ["<node>", "W<node>"]
        transitions:
          - {name: "Work<node>", kind: action, in: ["<node>"], out: ["W<node>"]}
          - &done {name: "Done<node>", kind: timed, rate: 1, in: ["W<node>"], out: ["<node>", "Nowhere"]}
      nav2:
        per: edge
        places: *pl
        transitions: *tr
      again:
        per: node
        places: ["<node>", "W<node>"]
        transitions: [*done]
    apply:
      - {template: nav2, edges: all}
      - {template: again, nodes: all}
    robots:
      - {at: L1, count: 2}
    """)


@pytest.mark.parametrize("files, main, expected", [
    ({"net.yaml": NET.replace("rate: 2", "rate: -2")}, "net.yaml",
     ["error: net.yaml:7:31: transition 'Back': rate: must be > 0 (got -2)"]),
    ({"net.yaml": NET.replace("- B", "- {name: B, tokens: -1}")}, "net.yaml",
     ["error: net.yaml:4:15: place 'B': tokens: must be >= 0 (got -1)"]),
    ({"net.yaml": NET + "places: [C]\n"}, "net.yaml",
     ["error: net.yaml:8:1: duplicate key 'places' (first at line 2, column 1)"]),
    ({"net.toml": doc("""
        kind = "net"
        places = [{ name = "A", tokens = 1 }, "B"]

        [[transitions]]
        name = "Go"
        kind = "action"
        in = ["A"]
        out = ["B"]

        [[transitions]]
        name = "Back"
        kind = "timed"
        rate = -1
        in = ["B"]
        out = ["A"]
        """)}, "net.toml", ["error: net.toml:13:1: transition 'Back': rate: must be > 0 (got -1)"]),
    ({"net.json": '{"kind": "net",\n "places": [{"name": "A", "tokens": 1}, "B"],\n "transitions": '
                  '[{"name": "Go", "kind": "action", "in": ["A"], "out": ["B"]},\n   {"name": "Back", '
                  '"kind": "timed", "rate": -3, "in": ["B"], "out": ["A"]}]}\n'}, "net.json",
     ["error: net.json:4:38: transition 'Back': rate: must be > 0 (got -3)"]),
    ({"mission.yaml": SHARED, "map.yaml": MAP}, "mission.yaml",
     # one written element wrong in its template's 3 instances: one line, counted (issue 25)
     ["error: mission.yaml:15:91: transition 'DoneL1': unknown place 'Nowhere' (and 2 more instances of "
      "template 'again')"]),
    ({"net.yaml": "kind: net\nplaces: [A\n"}, "net.yaml",
     [("error: net.yaml:3:1: invalid YAML: expected ',' or ']', but got the end of the file "
       "(while parsing a flow sequence started at line 2, column 9)")]),
], ids=["yaml-value", "yaml-flow-mapping", "yaml-duplicate-key", "toml", "json", "yaml-aliases", "yaml-syntax"])
def test_positions_as_before(gspnr, tmp_path, files, main, expected):
    """The exact lines the previous reader printed (positions through aliases included)."""
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    r = gspnr("validate", main)
    assert r.exit_code == 2 and r.stdout == "" and "Traceback" not in r.stderr
    assert r.stderr.splitlines() == expected


# --- output paths ----------------------------------------------------------------------------

def test_output_under_thousands_of_new_folders(gspnr, monkeypatch):
    """``-o d/d/.../x.json`` with 2,000 missing folders (a 4,000-character path) is written;
    creating them once recursed per folder (RecursionError, an internal error). Run from a
    short temporary folder: under pytest's own (``.../pytest-N/popen-gwK/test_...0``) the
    absolute path came within a few characters of Linux's PATH_MAX (4,096), and past it with
    the atomic writer's temporary name under pytest-xdist (ENAMETOOLONG, exit 2)."""
    base = Path(tempfile.mkdtemp(prefix="g"))
    monkeypatch.chdir(base)
    deep = Path("out", *["d"] * 2000, "net.json")
    assert len(str(base / deep)) + 64 < 4096, f"{base}: too long a temporary folder for this test"
    try:
        r = gspnr("compose", str(ROOT / "models" / "navigation.yaml"), "-o", str(deep))
        assert r.exit_code == 0, r.stderr
        assert json.loads((base / deep).read_text())["places"]
    finally:  # bottom-up, without recursion: shutil.rmtree recurses per folder
        (base / deep).unlink(missing_ok=True)
        for parent in (base / deep).parents:
            if parent.is_dir():
                parent.rmdir()
            if parent == base:
                break


def test_output_path_too_long_is_one_line(gspnr, tmp_path):
    """A folder name past NAME_MAX: exit 2, one line naming the (shortened) path, nothing written."""
    deep = Path("out", *["d" * 300] * 3, "net.json")
    r = gspnr("compose", str(ROOT / "models" / "navigation.yaml"), "-o", str(deep))
    assert r.exit_code == 2
    line = r.stderr.strip()
    assert "\n" not in line and "cannot write" in line and "net.json" in line
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").rglob("net.json"))
