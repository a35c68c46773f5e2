"""A small read-only GeoPackage reader: sqlite3 (standard library) plus shapely's WKB parser.

A GeoPackage is an SQLite database; each feature table stores its geometry as a "GeoPackage binary"
blob: the magic ``GP``, a version byte, a flags byte (byte order, envelope size, empty flag), the
int32 ``srs_id`` and an optional envelope, then plain WKB. :func:`read_geopackage` strips that header
and hands the WKB to :func:`shapely.from_wkb`, so no GDAL is needed (why: see the plugin README).

Every failure is a :class:`~geovla_core.errors.MapError` naming the file and the layer.
"""

from __future__ import annotations

import sqlite3
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from geovla_core.errors import MapError

__all__ = ["GeoPackage", "Layer", "read_geopackage", "check_sqlite_file", "geometry_from_gpkg_blob"]

SQLITE_MAGIC = b"SQLite format 3\x00"
# envelope sizes by the flags' bits 1-3 (GeoPackage 1.3, section 2.1.3)
_ENVELOPE_BYTES = {0: 0, 1: 32, 2: 48, 3: 48, 4: 64}


@dataclass
class Layer:
    """One table of a GeoPackage: ``fids`` (int64), ``geometry`` (shapely objects or None, in the file's
    CRS ``srs_id``), and the other columns as numpy arrays (object dtype keeps NULLs as None)."""

    name: str
    fids: np.ndarray
    geometry: np.ndarray | None
    columns: dict[str, np.ndarray] = field(default_factory=dict)
    srs_id: int | None = None
    geometry_type: str | None = None

    def __len__(self) -> int:
        return len(self.fids)

    def column(self, name: str) -> np.ndarray:
        try:
            return self.columns[name]
        except KeyError:
            raise KeyError(f"layer {self.name!r} has no column {name!r}; it has {sorted(self.columns)}") from None

    def rows(self) -> list[dict[str, Any]]:
        """Row dicts (``fid``, ``geometry``, columns) for code that prefers records."""
        names = list(self.columns)
        geoms = self.geometry if self.geometry is not None else [None] * len(self)
        return [{"fid": int(f), "geometry": g, **{n: self.columns[n][i] for n in names}}
                for i, (f, g) in enumerate(zip(self.fids, geoms))]


@dataclass
class GeoPackage:
    """The layers of a GeoPackage file and its spatial reference systems (``srs_id`` -> (organisation,
    code, WKT definition))."""

    path: Path
    layers: dict[str, Layer]
    srs: dict[int, tuple[str, int, str]]

    def layer(self, name: str) -> Layer:
        try:
            return self.layers[name]
        except KeyError:
            raise MapError(f"{self.path}: missing layer {name!r} (layers: {', '.join(sorted(self.layers)) or 'none'})") from None


def check_sqlite_file(path: Path) -> None:
    """Raise :class:`MapError` unless ``path`` is a complete SQLite file: right magic, and at least as
    many bytes as the page count in its header says (a truncated download fails here, by name)."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            head = fh.read(100)
    except OSError as exc:
        raise MapError(f"{path}: cannot read the map file ({exc.strerror})") from None
    if len(head) < 100 or not head.startswith(SQLITE_MAGIC):
        raise MapError(f"{path}: not a GeoPackage (no SQLite header; {size} bytes)")
    page_size = struct.unpack(">H", head[16:18])[0]
    page_size = 65536 if page_size == 1 else page_size
    pages = struct.unpack(">I", head[28:32])[0]
    if pages and size < page_size * pages:
        raise MapError(f"{path}: truncated GeoPackage ({size} bytes, its header says {page_size * pages})")


def geometry_from_gpkg_blob(blob: bytes | None, where: str):
    """A shapely geometry from one GeoPackage binary blob (None for NULL or an empty geometry)."""
    if blob is None:
        return None
    wkb = _strip_header(bytes(blob), where)
    if wkb is None:
        return None
    try:
        return shapely.from_wkb(wkb)
    except shapely.errors.GEOSException as exc:
        raise MapError(f"{where}: invalid WKB geometry ({exc})") from None


def _strip_header(blob: bytes, where: str) -> bytes | None:
    if len(blob) < 8 or blob[:2] != b"GP":
        raise MapError(f"{where}: geometry is not a GeoPackage binary blob")
    flags = blob[3]
    if flags & 0b0010_0000:
        raise MapError(f"{where}: extended GeoPackage geometry types are not supported")
    env = (flags >> 1) & 0b111
    if env not in _ENVELOPE_BYTES:
        raise MapError(f"{where}: invalid envelope code {env} in the geometry header")
    if flags & 0b0001_0000:  # empty geometry
        return None
    start = 8 + _ENVELOPE_BYTES[env]
    if len(blob) <= start:
        raise MapError(f"{where}: geometry blob ends inside its header")
    return blob[start:]


def _connect(path: Path) -> sqlite3.Connection:
    try:
        con = sqlite3.connect(f"file:{path.resolve()}?mode=ro&immutable=1", uri=True)
        con.execute("select count(*) from sqlite_master").fetchone()
        return con
    except sqlite3.DatabaseError as exc:
        raise MapError(f"{path}: not a readable GeoPackage ({exc})") from None


def read_geopackage(path: str | Path, layers: list[str] | None = None) -> GeoPackage:
    """Read the named tables (default: every table listed in ``gpkg_contents``) of a GeoPackage.

    Geometry stays in each layer's stored CRS (``Layer.srs_id``); reprojection is the caller's choice
    (:func:`geovla_plugin_nuplan.nuplan_map.read_nuplan_layers` puts nuPlan layers into the map's
    projected CRS).
    """
    path = Path(path)
    if not path.is_file():
        raise MapError(f"{path}: no such map file")
    check_sqlite_file(path)
    con = _connect(path)
    try:
        try:
            contents = {r[0]: r[1] for r in con.execute("select table_name, data_type from gpkg_contents")}
            geom_cols = {r[0]: (r[1], r[2], int(r[3])) for r in con.execute(
                "select table_name, column_name, geometry_type_name, srs_id from gpkg_geometry_columns")}
            srs = {int(r[0]): (str(r[1]), int(r[2]) if r[2] is not None else -1, str(r[3] or "")) for r in con.execute(
                "select srs_id, organization, organization_coordsys_id, definition from gpkg_spatial_ref_sys")}
        except sqlite3.DatabaseError as exc:
            raise MapError(f"{path}: not a GeoPackage (its GeoPackage system tables are unreadable: {exc})") from None
        wanted = list(contents) if layers is None else [n for n in layers if n in contents]
        out = {name: _read_layer(con, path, name, geom_cols.get(name)) for name in wanted}
    finally:
        con.close()
    return GeoPackage(path, out, srs)


def _read_layer(con: sqlite3.Connection, path: Path, name: str, geom: tuple[str, str, int] | None) -> Layer:
    where = f"{path}, layer {name!r}"
    try:
        info = con.execute(f'pragma table_info("{name}")').fetchall()
        if not info:
            raise MapError(f"{where}: listed in gpkg_contents but the table does not exist")
        pk = [r[1] for r in info if r[5]]
        cols = [r[1] for r in info]
        fid_col = pk[0] if pk else None
        geom_col = geom[0] if geom else None
        others = [c for c in cols if c not in (fid_col, geom_col)]
        select = ", ".join(f'"{c}"' for c in ([fid_col] if fid_col else []) + ([geom_col] if geom_col else []) + others)
        rows = con.execute(f'select {select} from "{name}"' + (f' order by "{fid_col}"' if fid_col else "")).fetchall()
    except sqlite3.DatabaseError as exc:
        raise MapError(f"{where}: unreadable ({exc})") from None
    k = 0
    if fid_col:
        fids = np.array([r[0] for r in rows], dtype=np.int64)
        k = 1
    else:
        fids = np.arange(1, len(rows) + 1, dtype=np.int64)
    geometry = None
    if geom_col:
        wkb = np.empty(len(rows), dtype=object)
        for i, r in enumerate(rows):
            blob = r[k]
            wkb[i] = None if blob is None else _strip_header(bytes(blob), f"{where}, fid {int(fids[i])}")
        try:
            geometry = shapely.from_wkb(wkb)  # one vectorised parse; None stays None
        except shapely.errors.GEOSException:  # find the bad row to name it
            geometry = np.empty(len(rows), dtype=object)
            for i, r in enumerate(rows):
                geometry[i] = geometry_from_gpkg_blob(r[k], f"{where}, fid {int(fids[i])}")
        k += 1
    columns = {}
    for j, c in enumerate(others):
        arr = np.empty(len(rows), dtype=object)
        arr[:] = [r[k + j] for r in rows]
        columns[c] = arr
    return Layer(name, fids, geometry, columns, srs_id=geom[2] if geom else None, geometry_type=geom[1] if geom else None)
