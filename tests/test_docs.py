"""The user documentation: README.md's shape, its figures against benchmarks/results/, its
commands table against the parser, the wording of README.md and docs/, the version, and one
results file per benchmark script.

To update a figure: rerun its benchmark (the results file changes), then write the value
this test asks for into README.md's figures table. A new row needs its entry in FIGURES."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from importlib.metadata import distribution, version
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
RESULTS = REPO / "benchmarks" / "results"
MAX_README_LINES = 200


def _ood(set_name: str, court: str = "fiba", config: str = "vote+refine") -> list:
    """mean / median cm and fallbacks of one eval_ood.py set (default post-processing)."""
    name = set_name if court == "fiba" else f"{set_name} [{court}]"
    path = ("sets", name, config)
    return [("ood_eval.json", path + ("mse_cm",), 1), ("ood_eval.json", path + ("median_cm",), 1),
            ("ood_eval.json", path + ("fallbacks",), 0)]


NO_SEARCH = "vote+refine, no search"


def _video(row: str) -> list:
    return [("video.json", ("aggregate", row, "mean_cm"), 2),
            ("video.json", ("aggregate", row, "jitter_cm"), 2)]


# README figures table: row label → the values its "value" cell prints, in order, each
# (results file, key path, decimals[, scale])
FIGURES = {
    "FIBA, hold-out looks (out of distribution)": _ood("appearance hold-out"),
    "FIBA, harsh (beyond the training ranges)": _ood("harsh"),
    "FIBA, in-distribution": _ood("in-distribution"),
    "FIBA, hold-out looks · in-distribution · harsh, with `--no-search`":
        _ood("appearance hold-out", config=NO_SEARCH) + _ood("in-distribution", config=NO_SEARCH)
        + _ood("harsh", config=NO_SEARCH),
    "NBA, hold-out looks · in-distribution (with `--no-search`)":
        _ood("appearance hold-out", "nba") + _ood("in-distribution", "nba")
        + _ood("appearance hold-out", "nba", NO_SEARCH) + _ood("in-distribution", "nba", NO_SEARCH),
    "NCAA, hold-out looks · in-distribution (with `--no-search`)":
        _ood("appearance hold-out", "ncaa") + _ood("in-distribution", "ncaa")
        + _ood("appearance hold-out", "ncaa", NO_SEARCH)
        + _ood("in-distribution", "ncaa", NO_SEARCH),
    "the constant mean camera, for scale": [("release_eval.json", ("mean_camera", "mse_cm"), 1)],
    "challenge crops: principal point px from the truth (centre assumption), focal length "
    "error %": [
        ("camera.json", ("crops", "default", "model", "pp_px", "median"), 1),
        ("camera.json", ("crops", "previous", "model", "pp_px", "median"), 1),
        ("camera.json", ("crops", "default", "model", "focal_pct", "median"), 2),
        ("camera.json", ("crops", "previous", "model", "focal_pct", "median"), 2)],
    "video, hold-out sequences: mean cm and jitter cm, against frame by frame":
        _video("video offline") + _video("predict, per frame"),
    "one venue adapted on its video in the default 15 min: another game's mean error change, "
    "per frame · `kalicalib video`": [
        ("adapt_venue.json", ("venues", "424242", "game_b_change"), 1, 100.0),
        ("adapt_venue.json", ("venues", "424242", "video_change"), 1, 100.0)],
    "post-processing per frame on one core, beside the network (fp32 torch, an AVX2-only AMD "
    "EPYC: a VNNI CPU runs both faster)": [
        ("postprocess.json", ("post_ms", "+ likelihood search and chooser (default)", "mean"), 1),
        ("postprocess.json", ("post_ms", "vote + refine + full camera (--no-search)", "mean"), 1),
        ("postprocess.json", ("network_ms",), 0)],
    "`kalicalib video` frames/s: without overlay, with overlay and minimap": [
        ("video_speed.json", ("no overlay", "fps_end_to_end"), 1),
        ("video_speed.json", ("overlay + minimap", "fps_end_to_end"), 1)],
    "`kalicalib demo` in a fresh process": [("release.json", ("demo_s",), 1)],
}
NUMBER = re.compile(r"-?\d+(?:\.\d+)?")


def _section(text: str, heading: str) -> str:
    match = re.search(rf"^## {re.escape(heading)}\n(.*?)(?=^## |\Z)", text, flags=re.M | re.S)
    assert match, f"README.md has no '## {heading}' section"
    return match.group(1)


def _table_rows(section: str) -> list[list[str]]:
    """The body rows of the section's Markdown table, as stripped cells."""
    rows = []
    for line in section.splitlines():
        if line.startswith("|") and not re.match(r"^\|[-| :]+\|$", line):
            rows.append([c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]])
    return rows[1:]  # the header row


def _lookup(spec) -> str:
    file, path, decimals, *scale = spec
    value = json.loads((RESULTS / file).read_text())
    for key in path:
        value = value[key]
    return f"{float(value) * (scale[0] if scale else 1.0):.{decimals}f}"


def test_readme_is_at_most_200_lines():
    n = len(README.read_text().splitlines())
    assert n <= MAX_README_LINES, f"README.md has {n} lines, at most {MAX_README_LINES}"


def test_readme_starts_with_the_two_commands():
    first = re.search(r"```(\w*)\n(.*?)```", README.read_text(), flags=re.S)
    assert first and first.group(1) == "bash"
    lines = first.group(2).strip().splitlines()
    assert len(lines) == 2, lines
    assert lines[0].startswith("python3 -m pip install") and lines[0].endswith("&& kalicalib demo")
    assert lines[1].startswith("python3 -m pip install") and "-m pytest" in lines[1]


def test_readme_figures_match_the_results_files():
    rows = _table_rows(_section(README.read_text(), "Figures"))
    assert {r[0] for r in rows} == set(FIGURES), "every figure row needs its entry in FIGURES"
    for label, value, command in rows:
        printed = NUMBER.findall(value.replace("−", "-"))
        expected = [_lookup(spec) for spec in FIGURES[label]]
        assert printed == expected, f"README figure {label!r}: prints {printed}, the results " \
                                    f"files give {expected}"
        script = re.match(r"`python (benchmarks/\w+\.py)", command)
        assert script and (REPO / script.group(1)).is_file(), command


def _options(parser) -> dict[str, set[str]]:
    """'demo' → its option strings; nested commands as 'dataset info'; '' → the top level."""
    import argparse

    out = {"": {s for a in parser._actions for s in a.option_strings}}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                for inner, opts in _options(sub).items():
                    out[f"{name} {inner}".strip()] = opts | out[""]
    return out


def test_readme_commands_table_matches_the_parser():
    from kalicalib.cli import build_parser

    options = _options(build_parser())
    rows = _table_rows(_section(README.read_text(), "Commands"))
    named = set()
    for cells in rows:
        for usage in cells[0].split("·"):
            words = re.search(r"kalicalib\s+((?:[a-z]+\s?){0,2})", usage)
            assert words, usage
            command = max((c for c in options if words.group(1).startswith(c)), key=len)
            named.add(command)
            for flag in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", usage):
                assert flag in options[command], f"README: `kalicalib {command}` has no {flag}"
    top = {c.split()[0] for c in options if c}
    assert top <= {c.split()[0] for c in named if c}, "a command is missing from README's table"


SESSION = re.compile(r"\bsessions?\b", flags=re.I)


def prose_mentions_of_sessions(markdown: str) -> list[str]:
    """The lines of ``markdown`` whose prose says "session(s)"; fenced code and inline
    code spans (e.g. onnxruntime's `InferenceSession`) do not count."""
    prose = re.sub(r"```.*?```", "", markdown, flags=re.S)
    hits = []
    for line in prose.splitlines():
        if SESSION.search(re.sub(r"`[^`]*`", "", line)):
            hits.append(line.strip())
    return hits


def test_the_session_check_catches_prose_and_spares_code():
    assert prose_mentions_of_sessions("Measured in the ninth session.\n") != []
    assert prose_mentions_of_sessions("Two Sessions later\n") != []
    assert prose_mentions_of_sessions("runs in an `InferenceSession` (onnxruntime)\n") == []
    code = "```python\nsess = ort.InferenceSession(p)  # one session\n```\n"
    assert prose_mentions_of_sessions(code) == []
    assert prose_mentions_of_sessions("obsessions, sessional\n") == []


def _user_docs() -> list[Path]:
    return [README, REPO / "CHANGELOG.md", REPO / "benchmarks" / "README.md",
            *sorted((REPO / "docs").rglob("*.md"))]


def test_readme_and_docs_do_not_speak_of_sessions():
    hits = {str(p.relative_to(REPO)): h for p in _user_docs()
            if (h := prose_mentions_of_sessions(p.read_text()))}
    assert hits == {}


def test_version_comes_from_the_package_metadata():
    import kalicalib

    out = subprocess.run([sys.executable, "-m", "kalicalib.cli", "--version"],
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == f"kalicalib {version('kalicalib')}" == f"kalicalib {kalicalib.__version__}"
    installed_from = json.loads(distribution("kalicalib").read_text("direct_url.json") or "{}")
    if Path(installed_from.get("url", "").removeprefix("file://")) != REPO:
        pytest.skip("the installed kalicalib is another checkout's: its metadata is not ours")
    declared = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    assert version("kalicalib") == declared


def test_one_results_file_per_benchmark_script():
    rows = _table_rows((REPO / "benchmarks" / "README.md").read_text())
    rows = [r for r in rows if r and r[0].startswith("`")]  # not the later tables' headers
    scripts = sorted(p.name for p in (REPO / "benchmarks").glob("*.py"))
    assert sorted(r[0].strip("`") for r in rows) == scripts, \
        "benchmarks/README.md must list every script once"
    named = sorted(r[3].strip("`") for r in rows)
    files = sorted(p.name for p in RESULTS.glob("*.json"))
    assert named == files, "benchmarks/results/ holds exactly one file per script, as listed"


def test_no_code_reads_the_archive():
    for root in ("kalicalib", "benchmarks", "tests", "docs/scripts"):
        for path in (REPO / root).rglob("*.py"):
            if path == Path(__file__).resolve():
                continue
            assert "archive" not in path.read_text(), f"{path} mentions the results archive"


def test_the_results_files_the_docs_name_exist():
    named = {m for p in _user_docs() for m in re.findall(r"benchmarks/results/[\w/]+\.json",
                                                          p.read_text())}
    assert named and sorted(n for n in named if not (REPO / n).is_file()) == []


def test_every_docs_page_is_in_the_mkdocs_nav():
    """mkdocs --strict (run by CI) fails on a page left out of the nav; this says so sooner."""
    config = yaml.safe_load((REPO / "mkdocs.yml").read_text())

    def pages(node) -> set[str]:
        if isinstance(node, str):
            return {node}
        if isinstance(node, list):
            return set().union(*(pages(item) for item in node))
        if isinstance(node, dict):
            return set().union(*(pages(value) for value in node.values()))
        return set()

    in_nav = pages(config["nav"])
    docs = REPO / "docs"
    on_disk = {p.relative_to(docs).as_posix() for p in docs.rglob("*.md")
               if not p.relative_to(docs).as_posix().startswith("scripts/")}
    assert on_disk - in_nav == set(), "docs pages missing from mkdocs.yml's nav"
    assert in_nav - on_disk == set(), "mkdocs.yml's nav names pages that do not exist"
