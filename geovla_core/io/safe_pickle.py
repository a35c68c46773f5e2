"""An allow-listed unpickler for foreign pickles (NAVSIM metric caches and submissions, OpenScene logs).

``pickle.load`` runs whatever callables a file names, so geovla never calls it on a user's file. Here the
caller lists exactly the globals its format holds, each mapped to a replacement; any other global is
refused with a one-line :class:`PickleRefusedError` naming the file and the class::

    from geovla_core.io import NUMPY_GLOBALS, safe_load, stand_ins

    ALLOWED = {**NUMPY_GLOBALS, **stand_ins("navsim.common.dataclasses.Trajectory")}
    obj = safe_load("submission.pkl", ALLOWED, format_name="NAVSIM submission")
    obj["predictions"][0]["<token>"].state["poses"]        # the pickled instance state, as a dict

A replacement is whatever the pickle would have called: a function (``shapely.io.from_wkb`` ->
``shapely.from_wkb``), a class built with constructor arguments, or a :class:`StandIn` subclass that
records the constructor arguments (``.args``) and the pickled state (``.state``, ``__dict__`` and
``__slots__`` entries merged) of a class that is not installed. Files compressed with xz/lzma (NAVSIM's
``metric_cache.pkl``) or gzip are recognised by their magic bytes.

:data:`NUMPY_GLOBALS` holds numpy's array/scalar/dtype reconstruction functions under both their
numpy 1 (``numpy.core``) and numpy 2 (``numpy._core``) names, so files written with either load with
either; object dtypes are refused (their contents would bypass the allow-list).
"""

from __future__ import annotations

import _compat_pickle
import collections
import gzip
import io
import lzma
import pickle
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..errors import DatasetError

Allowed = Mapping[tuple[str, str], Any]

_XZ_MAGIC = b"\xfd7zXZ\x00"
_GZIP_MAGIC = b"\x1f\x8b"


class PickleFormatError(DatasetError):
    """A pickle file cannot be read: missing, truncated, corrupt compression or an unexpected value."""


class PickleRefusedError(PickleFormatError):
    """A pickle names a global outside the allow-list of its format; the message names file and class."""

    def __init__(self, message: str, module: str = "", name: str = ""):
        super().__init__(message)
        self.module = module
        self.name = name

    @property
    def qualname(self) -> str:
        return f"{self.module}.{self.name}"


class StandIn:
    """Stands in for a foreign class that is not installed: keeps what pickle hands to it.

    ``args`` / ``kwargs``: constructor arguments (``cls(*args)`` or ``cls.__new__(cls, *args)``);
    ``state``: the BUILD state as one dict (``__dict__`` and ``__slots__`` entries merged), or the raw
    state when it is not a dict. ``obj[key]`` reads ``state[key]``. Subclasses made by :func:`stand_in`
    carry the foreign class's dotted name in ``foreign``.
    """

    foreign: str = ""

    def __new__(cls, *args: Any, **kwargs: Any) -> StandIn:
        obj = super().__new__(cls)
        obj.args = args
        obj.kwargs = kwargs
        obj.state = {}
        return obj

    def __init__(self, *args: Any, **kwargs: Any) -> None:  # arguments are kept by __new__
        pass

    def __setstate__(self, state: Any) -> None:
        if isinstance(state, tuple) and len(state) == 2 and (state[0] is None or isinstance(state[0], dict)) \
                and isinstance(state[1], dict):
            merged = dict(state[0] or {})  # (instance __dict__, __slots__ values)
            merged.update(state[1])
            self.state = merged
        else:
            self.state = state

    def __getitem__(self, key: str) -> Any:
        try:
            return self.state[key]
        except (KeyError, TypeError):
            raise PickleFormatError(f"pickled {self.foreign or type(self).__name__} has no field {key!r}") from None

    def get(self, key: str, default: Any = None) -> Any:
        return self.state.get(key, default) if isinstance(self.state, dict) else default

    def __repr__(self) -> str:
        keys = list(self.state) if isinstance(self.state, dict) else type(self.state).__name__
        return f"<stand-in {self.foreign} args={len(self.args)} state={keys}>"


def stand_in(qualname: str) -> type[StandIn]:
    """A :class:`StandIn` subclass for the foreign class ``"package.module.ClassName"``."""
    return type(qualname.rsplit(".", 1)[-1], (StandIn,), {"foreign": qualname, "__module__": __name__})


def stand_ins(*qualnames: str) -> dict[tuple[str, str], type[StandIn]]:
    """``{(module, name): stand-in class}`` for each dotted class name (an allow-list fragment)."""
    out = {}
    for q in qualnames:
        module, _, name = q.rpartition(".")
        if not module:
            raise ValueError(f"{q!r}: expected a dotted 'module.Class' name")
        out[(module, name)] = stand_in(q)
    return out


def _latin1_encode(text: str, encoding: str = "utf-8") -> bytes:
    """Protocol 2 spells ``bytes`` as ``_codecs.encode(text, "latin1")``; no other codec is allowed."""
    if encoding not in ("latin1", "latin-1") or not isinstance(text, str):
        raise PickleFormatError(f"_codecs.encode with {encoding!r} refused (only latin1 bytes are allowed)")
    return text.encode("latin1")


def _numpy_globals() -> dict[tuple[str, str], Any]:
    import numpy as np

    try:  # numpy >= 2 (numpy.core is a deprecated alias there)
        from numpy._core import multiarray, numeric
    except ImportError:  # pragma: no cover - numpy 1.x
        from numpy.core import multiarray, numeric

    def dtype(*args: Any) -> np.dtype:
        dt = np.dtype(*args)
        if dt.hasobject:  # object arrays would unpickle arbitrary objects outside this list
            raise PickleFormatError(f"object dtype {dt} refused (arrays of Python objects are not allowed)")
        return dt

    out: dict[tuple[str, str], Any] = {("numpy", "dtype"): dtype, ("numpy", "ndarray"): np.ndarray,
                                       ("_codecs", "encode"): _latin1_encode}
    for prefix in ("numpy.core", "numpy._core"):
        out[(f"{prefix}.multiarray", "_reconstruct")] = multiarray._reconstruct
        out[(f"{prefix}.multiarray", "scalar")] = multiarray.scalar
        out[(f"{prefix}.numeric", "_frombuffer")] = numeric._frombuffer
    return out


#: numpy's ndarray / scalar / dtype reconstruction (protocols 2-5, numpy 1 and 2 names; protocol 2's bytes)
NUMPY_GLOBALS: dict[tuple[str, str], Any] = _numpy_globals()

#: containers pickle protocol 2 spells as globals (protocol 4+ has opcodes for them)
BUILTIN_GLOBALS: dict[tuple[str, str], Any] = {
    ("builtins", "set"): set,
    ("builtins", "frozenset"): frozenset,
    ("builtins", "complex"): complex,
    ("builtins", "bytearray"): bytearray,
    ("collections", "OrderedDict"): collections.OrderedDict,
}


class _AllowListUnpickler(pickle.Unpickler):
    def __init__(self, file: io.BufferedIOBase, allowed: Allowed, where: str, format_name: str):
        super().__init__(file)
        self._allowed = allowed
        self._where = where
        self._format = format_name

    def find_class(self, module: str, name: str) -> Any:
        # Python 2 names (protocols < 3), mapped as pickle's own find_class does (__builtin__ -> builtins)
        module, name = _compat_pickle.NAME_MAPPING.get((module, name), (module, name))
        module = _compat_pickle.IMPORT_MAPPING.get(module, module)
        try:
            return self._allowed[(module, name)]
        except KeyError:
            raise PickleRefusedError(
                f"{self._where}: refused to unpickle {module}.{name}: not one of the {len(self._allowed)} "
                f"classes {self._format} files hold (wrong file, other version, or unsafe)", module, name) from None

    def persistent_load(self, pid: Any) -> Any:
        raise PickleFormatError(f"{self._where}: persistent id {pid!r} refused ({self._format} files hold none)")


def _decompress(data: bytes, where: str) -> bytes:
    try:
        if data.startswith(_XZ_MAGIC):
            return lzma.decompress(data)
        if data.startswith(_GZIP_MAGIC):
            return gzip.decompress(data)
    except (lzma.LZMAError, EOFError, OSError, zlib.error) as exc:
        kind = "xz" if data.startswith(_XZ_MAGIC) else "gzip"
        raise PickleFormatError(f"{where}: truncated or corrupt {kind} stream ({exc})") from None
    return data


def safe_loads(data: bytes, allowed: Allowed, *, where: str = "<bytes>", format_name: str = "these") -> Any:
    """Unpickle ``data`` (xz/gzip-compressed or plain) allowing only the globals in ``allowed``.

    Raises :class:`PickleRefusedError` for any other global, :class:`PickleFormatError` for truncated or
    corrupt data; both messages start with ``where``.
    """
    data = _decompress(bytes(data), where)
    try:
        return _AllowListUnpickler(io.BytesIO(data), allowed, where, format_name).load()
    except PickleFormatError as exc:
        msg = str(exc)
        if isinstance(exc, PickleRefusedError) or msg.startswith(where):
            raise
        raise PickleFormatError(f"{where}: {msg}") from None
    except (pickle.UnpicklingError, EOFError) as exc:
        raise PickleFormatError(f"{where}: truncated or corrupt pickle ({type(exc).__name__}: {exc or 'ran out of input'})") from None
    except (TypeError, ValueError, AttributeError, IndexError, KeyError, OverflowError, MemoryError) as exc:
        raise PickleFormatError(f"{where}: unexpected value while unpickling ({type(exc).__name__}: {exc})") from None


def safe_load(path: str | Path, allowed: Allowed, *, format_name: str = "these") -> Any:
    """:func:`safe_loads` on the bytes of ``path``; errors name the file."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise PickleFormatError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise PickleFormatError(f"{path}: is a directory, expected a pickle file") from None
    except OSError as exc:
        raise PickleFormatError(f"{path}: cannot read ({exc.strerror or exc})") from None
    return safe_loads(data, allowed, where=str(path), format_name=format_name)
