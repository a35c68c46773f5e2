"""The allow-listed unpickler: exactly the listed globals load, anything else is refused by name."""

from __future__ import annotations

import gzip
import lzma
import os
import pickle
from pathlib import Path

import numpy as np
import pytest

from geovla_core.io import (
    BUILTIN_GLOBALS,
    NUMPY_GLOBALS,
    PickleFormatError,
    PickleRefusedError,
    StandIn,
    safe_load,
    safe_loads,
    stand_ins,
)


class _Slotted:
    __slots__ = ("x", "y")

    def __init__(self, x, y):
        self.x, self.y = x, y


class _Plain:
    def __init__(self, a):
        self.a = a
        self.arr = np.arange(4.0)


class _Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned",))


MOD = __name__


@pytest.mark.parametrize("protocol", [2, 4, 5])
def test_numpy_arrays_and_scalars_round_trip(protocol):
    obj = {"a": np.arange(12, dtype=np.float64).reshape(3, 4), "s": np.float64(1.5), "i": np.int32(7),
           "f": np.asfortranarray(np.ones((2, 3), dtype=np.float32)), "t": (1, "x", None, b"raw")}
    out = safe_loads(pickle.dumps(obj, protocol=protocol), NUMPY_GLOBALS)
    np.testing.assert_array_equal(out["a"], obj["a"])
    assert out["a"].dtype == np.float64 and out["f"].dtype == np.float32 and out["f"].flags.f_contiguous
    assert out["s"] == 1.5 and type(out["s"]) is np.float64 and out["i"] == 7
    assert out["t"] == (1, "x", None, b"raw")


def test_stand_in_keeps_dict_and_slot_state():
    allowed = {**NUMPY_GLOBALS, **stand_ins(f"{MOD}._Slotted", f"{MOD}._Plain")}
    out = safe_loads(pickle.dumps([_Slotted(1.0, 2.0), _Plain("z")], protocol=5), allowed)
    assert isinstance(out[0], StandIn) and out[0].foreign == f"{MOD}._Slotted"
    assert out[0].state == {"x": 1.0, "y": 2.0}
    assert out[1]["a"] == "z" and out[1]["arr"].tolist() == [0.0, 1.0, 2.0, 3.0]
    with pytest.raises(PickleFormatError, match="has no field 'missing'"):
        out[1]["missing"]


def test_a_global_outside_the_allow_list_is_refused_with_file_and_class(tmp_path: Path):
    f = tmp_path / "bad.pkl"
    f.write_bytes(pickle.dumps({"x": _Evil()}))
    with pytest.raises(PickleRefusedError) as exc:
        safe_load(f, NUMPY_GLOBALS, format_name="test")
    msg = str(exc.value)
    assert "\n" not in msg and str(f) in msg and f"{os.system.__module__}.system" in msg
    assert exc.value.name == "system"
    # a class that exists but is not listed is refused just the same
    f.write_bytes(pickle.dumps(_Plain("a")))
    with pytest.raises(PickleRefusedError, match=rf"{MOD}\._Plain"):
        safe_load(f, NUMPY_GLOBALS)


def test_builtin_containers_are_opt_in():
    data = pickle.dumps({1, 2}, protocol=2)  # protocol 2 spells sets as builtins.set
    with pytest.raises(PickleRefusedError, match="builtins.set"):
        safe_loads(data, NUMPY_GLOBALS)
    assert safe_loads(data, {**NUMPY_GLOBALS, **BUILTIN_GLOBALS}) == {1, 2}


def test_object_arrays_are_refused():
    data = pickle.dumps(np.array([_Evil()], dtype=object), protocol=4)
    with pytest.raises(PickleFormatError, match="object dtype"):
        safe_loads(data, NUMPY_GLOBALS, where="objs.pkl")


def test_compressed_and_truncated_files(tmp_path: Path):
    raw = pickle.dumps({"a": np.arange(3.0)}, protocol=5)
    xz, gz = tmp_path / "a.pkl", tmp_path / "b.pkl.gz"
    xz.write_bytes(lzma.compress(raw, preset=0))
    gz.write_bytes(gzip.compress(raw))
    assert safe_load(xz, NUMPY_GLOBALS)["a"].tolist() == [0.0, 1.0, 2.0]
    assert safe_load(gz, NUMPY_GLOBALS)["a"].tolist() == [0.0, 1.0, 2.0]
    cut = tmp_path / "cut.pkl"
    cut.write_bytes(lzma.compress(raw, preset=0)[:-20])
    with pytest.raises(PickleFormatError, match=r"cut\.pkl: truncated or corrupt xz stream"):
        safe_load(cut, NUMPY_GLOBALS)
    cut.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(PickleFormatError, match=r"cut\.pkl: truncated or corrupt pickle"):
        safe_load(cut, NUMPY_GLOBALS)
    with pytest.raises(PickleFormatError, match="no such file"):
        safe_load(tmp_path / "missing.pkl", NUMPY_GLOBALS)
    with pytest.raises(PickleFormatError, match="not a pickle|truncated or corrupt pickle"):
        safe_loads(b"hello world", NUMPY_GLOBALS, where="text.pkl")


def test_numpy1_global_names_load():
    # files written with numpy 1.x (NAVSIM's environment) name numpy.core.*, numpy 2 writes numpy._core.*
    data = pickle.dumps(np.arange(3.0), protocol=2)
    assert b"numpy._core" in data or b"numpy.core" in data
    legacy = data.replace(b"numpy._core", b"numpy.core")
    assert safe_loads(legacy, NUMPY_GLOBALS).tolist() == [0.0, 1.0, 2.0]
