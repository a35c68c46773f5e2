"""The README's "Use it on NAVSIM" section: the bundled-data command runs as written (from another folder),
and every command of the NAVSIM workflow parses with the options the CLIs really have."""

from __future__ import annotations

import re
import shlex
import subprocess
from pathlib import Path

README = Path(__file__).resolve().parents[3] / "README.md"


def _section() -> str:
    text = README.read_text(encoding="utf-8")
    start = text.index("## Use it on NAVSIM")
    return text[start:text.index("\n## ", start + 10)]


def _blocks() -> list[str]:
    return re.findall(r"```bash\n(.*?)```", _section(), re.S)


def _commands(block: str) -> list[list[str]]:
    joined = block.replace("\\\n", " ")
    return [shlex.split(line, comments=True) for line in joined.splitlines()
            if line.strip() and not line.strip().startswith("#")]


def test_the_bundled_data_example_runs_as_written(tmp_path: Path):
    block = next(b for b in _blocks() if "sample-data" in b)
    r = subprocess.run(["bash", "-euo", "pipefail", "-c", block], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert "44.0" in r.stdout and "valid: 60  invalid: 0" in r.stdout  # NAVSIM's mean PDMS 0.4401...


def test_every_workflow_command_parses():
    from geovla_core.cli.main import build_parser

    from geovla_adapter_navsim import cli as navsim_cli

    seen = set()
    for block in _blocks():
        for argv in _commands(block):
            if argv[0] == "geovla":
                build_parser().parse_args(argv[1:])  # exits (SystemExit) on an unknown option
                seen.add(argv[1])
            elif argv[0] == "geovla-navsim":
                navsim_cli.build_parser().parse_args(argv[1:])
                seen.add(f"geovla-navsim {argv[1]}")
    assert {"scenes", "qa", "finetune", "plan", "evaluate", "geovla-navsim submission"} <= seen


def test_the_agent_command_names_the_shipped_config():
    block = next(b for b in _blocks() if "run_pdm_score.py" in b)
    assert "agent=geovla" in block and "pkg://geovla_adapter_navsim.config" in block
    from geovla_adapter_navsim.cli import AGENT_CONFIG, NAVSIM_COMMON_CONFIG

    assert AGENT_CONFIG in block and NAVSIM_COMMON_CONFIG in block
    assert (Path(__file__).resolve().parents[1] / "geovla_adapter_navsim" / "config" / "agent" / "geovla.yaml").is_file()
