"""Reading the runnable parts of README.md and CONTRIBUTING.md, and a throwaway environment to run them in."""

from __future__ import annotations

import os
import re
import site
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def section(markdown: str, heading: str) -> str:
    """The text of the ``## heading`` section (up to the next heading of level 2)."""
    start = markdown.index(f"## {heading}\n")
    nxt = markdown.find("\n## ", start + 4)
    return markdown[start: nxt if nxt >= 0 else len(markdown)]


def blocks(text: str, language: str) -> list[str]:
    """The fenced code blocks of ``language`` in ``text``, in order."""
    return re.findall(rf"```{language}\n(.*?)```", text, flags=re.S)


def file_blocks(markdown: str) -> dict[str, str]:
    """``### N. `path` `` headings and the fenced block that follows each: path -> content."""
    found = re.findall(r"^### \d+\. `([^`]+)`\n(?:.*?\n)??```[a-z]*\n(.*?)```", markdown, flags=re.S | re.M)
    return dict(found)


def clean_env(**extra: str) -> dict[str, str]:
    """The environment a user has: no GEOVLA_* switches, no pytest internals."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("GEOVLA_", "PYTEST_"))}
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", **extra)
    return env


def child_venv(where: Path) -> Path:
    """A fresh virtual environment that sees this one's packages (a ``.pth`` line) but installs into its own
    site-packages, so ``pip install -e`` there leaves this environment untouched; returns its ``bin``."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(where)], check=True)
    bin_dir = where / "bin"
    py = bin_dir / "python"
    own = subprocess.run([str(py), "-c", "import site; print(site.getsitepackages()[0])"], capture_output=True,
                         text=True, check=True).stdout.strip()
    parents = [p for p in site.getsitepackages() if Path(p).is_dir()]
    # "import" lines of a .pth run at start-up: addsitedir also runs the parent's own .pth files (editable installs)
    Path(own, "geovla_parent_env.pth").write_text("".join(f"import site; site.addsitedir({p!r})\n" for p in parents))
    scripts = {"pip": "from pip._internal.cli.main import main",  # pip, pytest, geovla: the parent's code,
               "pytest": "from pytest import console_main as main",  # run by the child's interpreter
               "geovla": "from geovla_core.cli.main import main"}
    for tool, line in scripts.items():
        (bin_dir / tool).write_text(f"#!{py}\nimport sys\n{line}\nsys.exit(main())\n")
        (bin_dir / tool).chmod(0o755)
    return bin_dir


def run_shell(script: str, cwd: Path, bin_dir: Path, timeout: int = 900) -> subprocess.CompletedProcess:
    """``script`` line by line in bash (stop at the first failure), with ``bin_dir`` first on PATH."""
    env = clean_env(PATH=f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}", VIRTUAL_ENV=str(bin_dir.parent),
                    PIP_NO_BUILD_ISOLATION="0", PIP_NO_INDEX="1", PIP_DISABLE_PIP_VERSION_CHECK="1")
    return subprocess.run(["bash", "-euo", "pipefail", "-c", script], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)
