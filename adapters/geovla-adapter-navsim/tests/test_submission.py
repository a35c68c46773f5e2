"""NAVSIM submission pickles: the reference one read without navsim, ours written and read back."""

from __future__ import annotations

import pickle
import pickletools
from pathlib import Path

import numpy as np
import pytest

from geovla_adapter_navsim.submission import SubmissionError, read_submission, read_submission_header, write_submission
from geovla_core import Trajectory
from geovla_core.io import PickleFormatError, PickleRefusedError

SUBMISSION = Path(__file__).resolve().parent / "data" / "navsim-metric-cache" / "submission.pkl"


def _globals(path: Path) -> set[tuple[str, str]]:
    """(module, name) of every global a pickle references (strings tracked through the memo)."""
    out, stack, memo = set(), [], {}
    for op, arg, _ in pickletools.genops(path.read_bytes()):
        if op.name in ("SHORT_BINUNICODE", "BINUNICODE", "UNICODE"):
            stack.append(arg)
        elif op.name == "MEMOIZE":
            memo[len(memo)] = stack[-1] if stack else None
        elif op.name in ("BINGET", "LONG_BINGET"):
            stack.append(memo.get(arg))
        elif op.name == "STACK_GLOBAL":
            out.add((stack[-2], stack[-1]))
        elif op.name == "GLOBAL":
            out.add(tuple(arg.split(" ", 1)))
        if op.name not in ("SHORT_BINUNICODE", "BINUNICODE", "UNICODE", "MEMOIZE", "BINGET", "LONG_BINGET"):
            if op.name != "STACK_GLOBAL":
                stack.append(object())
    return out


def test_reads_navsims_own_submission():
    preds = read_submission(SUBMISSION)
    assert len(preds) == 60
    t = preds["s1_000_reverse_intersection"]
    assert isinstance(t, Trajectory) and t.poses.shape == (8, 3) and t.interval_s == 0.5
    assert read_submission_header(SUBMISSION)["team_name"] == "navsim-ref"


def test_written_submission_reads_back_bit_exact_with_navsims_globals(tmp_path: Path):
    preds = read_submission(SUBMISSION)
    out = write_submission(preds, tmp_path / "sub.pkl", team_name="team", authors=["a", "b"])
    back = read_submission(out)
    assert set(back) == set(preds)
    assert all(np.array_equal(back[k].poses, preds[k].poses) and back[k].interval_s == 0.5 for k in preds)
    assert read_submission_header(out) == {"team_name": "team", "authors": ["a", "b"], "email": "",
                                           "institution": "", "country / region": ""}
    # the same classes NAVSIM's own writer references (numpy under numpy 1's names, as NAVSIM reads them)
    ref = _globals(SUBMISSION)
    assert ("navsim.common.dataclasses", "Trajectory") in ref and ("numpy.core.multiarray", "_reconstruct") in ref
    assert _globals(out) == ref
    assert not list(tmp_path.glob(".*tmp*"))  # written through a temporary file, renamed


def test_other_samplings_and_float32_poses(tmp_path: Path):
    poses = np.linspace(0, 1, 30, dtype=np.float32).reshape(10, 3)
    out = write_submission({"tok": Trajectory(poses, interval_s=0.4)}, tmp_path / "s.pkl")
    t = read_submission(out)["tok"]
    assert t.interval_s == 0.4 and np.array_equal(t.poses, poses.astype(np.float64))


def test_bad_submissions_are_named(tmp_path: Path):
    f = tmp_path / "bad.pkl"
    f.write_bytes(pickle.dumps({"team_name": "x"}))
    with pytest.raises(SubmissionError, match=r"bad\.pkl: expected a dict with 'predictions'"):
        read_submission(f)
    f.write_bytes(pickle.dumps({"predictions": [{"t": Path("x")}]}))
    with pytest.raises(PickleRefusedError, match=r"bad\.pkl: refused to unpickle pathlib\.PosixPath"):
        read_submission(f)
    f.write_bytes(pickle.dumps({"predictions": [{"t": [[0.0, 0.0, 0.0]]}]}))
    with pytest.raises(SubmissionError, match=r"bad\.pkl \(t\): expected a navsim Trajectory, got list"):
        read_submission(f)
    f.write_bytes(SUBMISSION.read_bytes()[:3000])
    with pytest.raises(PickleFormatError, match=r"bad\.pkl: truncated or corrupt pickle"):
        read_submission(f)
