"""Commands that build no model import no torch: ``geovla --help``, ``geovla plugins``, ``geovla map info``
(every installed plugin is discovered and registered without importing torch; issue 15, CLI start)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

MAP = Path(__file__).resolve().parents[2] / "geovla_core" / "data" / "maps" / "opendrive" / "curve_road_mixed.xodr"
CHECK = ("import sys\nfrom geovla_core.cli.main import main\n"
         "try:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
         "heavy = sorted(m for m in ('torch', 'transformers', 'peft') if m in sys.modules)\n"
         "print('HEAVY', ','.join(heavy) or '-', file=sys.stderr)")


@pytest.mark.parametrize("argv", [["--help"], ["plugins"], ["map", "info", str(MAP)]], ids=["help", "plugins", "map-info"])
def test_command_imports_no_torch(argv, tmp_path):
    p = subprocess.run([sys.executable, "-c", CHECK, *argv], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert "HEAVY -" in p.stderr, p.stderr[-2000:]
