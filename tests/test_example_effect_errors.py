"""An effect example given data too small for its Geo-QA draw stops with one line, not a traceback."""

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("geovla_plugin_dynvla")

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "past_frame_effect.py"


def test_too_few_scenes_is_one_line_error(tmp_path):
    r = subprocess.run([sys.executable, str(EXAMPLE), "--out", str(tmp_path / "run"), "--scenes", "24", "--eval", "8",
                        "--epochs", "1"], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert "Traceback" not in r.stderr
    assert lines[-1].startswith("past_frame_effect.py: error: category 'intersection'"), r.stderr
