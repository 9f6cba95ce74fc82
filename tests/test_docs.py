"""The contracts in docs/ match the code: every command-line option and exit code is in docs/CLI.md,
the example of docs/API.md runs, and no docstring cites the design notes that the repository does
not hold."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import click
import pytest

from drumsim.cli import main
from drumsim.errors import EXIT_NAMES

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _cli_sections() -> dict[str, str]:
    """docs/CLI.md split at its `## \\`drumsim CMD ...\\`` headings: command name → section text."""
    text = (DOCS / "CLI.md").read_text(encoding="utf-8")
    out = {}
    for m in re.finditer(r"^## `drumsim (\w+)[^`]*`\n(.*?)(?=^## |\Z)", text, re.S | re.M):
        out[m.group(1)] = m.group(2)
    return out


@pytest.mark.parametrize("name", sorted(main.commands))
def test_every_option_of_every_command_is_in_cli_md(name):
    sections = _cli_sections()
    assert name in sections, f"docs/CLI.md has no section for `drumsim {name}`"
    cmd = main.commands[name]
    for p in cmd.params:
        if isinstance(p, click.Option) and p.name != "help":
            for opt in p.opts:
                assert f"`{opt}" in sections[name] or f", {opt}" in sections[name], \
                    f"docs/CLI.md, `drumsim {name}`: option {opt} is not documented"
        elif isinstance(p, click.Argument):
            assert p.name.upper() in sections[name] or p.name.upper() in _heading(name), \
                f"docs/CLI.md, `drumsim {name}`: argument {p.name.upper()} is not documented"


def _heading(name: str) -> str:
    m = re.search(rf"^## `drumsim {name}[^`]*`", (DOCS / "CLI.md").read_text(encoding="utf-8"), re.M)
    return m.group(0) if m else ""


def test_cli_md_documents_no_option_the_command_does_not_have():
    sections = _cli_sections()
    for name, text in sections.items():
        have = {o for p in main.commands[name].params for o in getattr(p, "opts", [])}
        table_opts = re.findall(r"^\| `(-[^`\s]+)", text, re.M)
        for row in table_opts:
            opts = {o.strip() for o in row.split(",")}
            assert opts & have, f"docs/CLI.md, `drumsim {name}`: {row} is not an option of the command"


def test_every_exit_code_is_in_the_table_of_cli_md():
    text = (DOCS / "CLI.md").read_text(encoding="utf-8")
    table = text[text.index("## Exit codes"):text.index("## BENCH lines")]
    for code, meaning in EXIT_NAMES.items():
        assert re.search(rf"^\| {code} \| {re.escape(meaning)} \|", table, re.M), \
            f"docs/CLI.md exit codes: no row '| {code} | {meaning} |'"


def test_the_example_of_api_md_runs(tmp_path):
    text = (DOCS / "API.md").read_text(encoding="utf-8")
    code = text[text.index("## An example"):].split("```python\n", 1)[1].split("```", 1)[0]
    code = code.replace("/tmp/apiex/run", str(tmp_path / "run"))
    script = tmp_path / "example.py"
    script.write_text(code, encoding="utf-8")
    out = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "bit-identical: True" in out.stdout
    assert "exit code 0" in out.stdout
    assert (tmp_path / "run" / "trajectory.h5").is_file()


# Files being edited elsewhere when the citations moved to docs/: their citations of the design
# notes go when that work lands (the lead has the replacements). No other file may cite them.
PENDING: set[str] = set()   # every citation now points into docs/


def test_nothing_cites_the_design_notes_the_repository_does_not_hold():
    files = [p for d in ("drumsim", "tests", "scripts", "docs") for p in (ROOT / d).rglob("*")
             if p.suffix in (".py", ".md") and p.is_file()] + [ROOT / "README.md"]
    cited = sorted(str(p.relative_to(ROOT)) for p in files
                   if re.search(r"DESIGN(?:'s)? ?§", p.read_text(encoding="utf-8")))
    assert set(cited) <= PENDING, f"cite docs/ instead of the design notes: {sorted(set(cited) - PENDING)}"
