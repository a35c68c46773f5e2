"""The scene dataset on disk, its writer and its lazy, validating loader.

Layout of a dataset directory::

    manifest.json     format version, camera, counts by command / map / kind / scenario / split, holdout
                      maps, and one short summary per record (token, split, map, kind, command, scenario)
    scenes.jsonl      one JSON record per scene (see Scene.to_record), in the same order
    front/<token>.png the front-camera image of each scene (RGB)

The manifest's ``floats`` says how the records keep their floats: ``rounded`` (poses to 0.1 mm / 1e-4 rad,
velocities, sizes and the route to 1 mm; what ``geovla scenes build`` writes, and every dataset written before
the field existed) or ``exact`` (full precision, so every scene reads back bit for bit; what a recorded-dataset
source such as NAVSIM's writes, see :func:`geovla_core.scenes.sources.build_from_source`). Both read the same.

The loader indexes the byte offset of every line when opened and parses a record only when it is
asked for, so ``SceneDataset(root)[i]`` costs one line and one image. Every record is validated on
read; a problem raises :class:`~geovla_core.errors.DatasetError` naming the file, the line and the field.
"""

from __future__ import annotations

import copy
import functools
import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import numpy as np
from PIL import Image

from geovla_core.errors import DatasetError, GeovlaError
from geovla_core.types import CURRENT_FRAME, Command, EgoState, PlanningInput, Trajectory, check_input_frames

from .camera import CameraConfig
from .scene import AgentTracks, MapRef, Route, Scene

__all__ = ["FORMAT", "FORMAT_VERSION", "DatasetWriter", "SceneDataset", "SceneSample", "record_to_scene"]

FORMAT = "geovla-scenes"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
RECORDS = "scenes.jsonl"
IMAGE_DIR = "front"


@dataclass(frozen=True)
class SceneSample:
    """What a training or scoring loop reads: the planner's input, the expert, and the full scene
    (world ego pose, tracks, route and map reference, for the scorer and for Geo-QA)."""

    input: PlanningInput
    expert: Trajectory
    scene: Scene


class DatasetWriter:
    """Writes scenes (with images) into a new dataset directory; :meth:`close` writes the manifest.
    ``exact_floats`` stores every float at full precision (manifest ``floats: exact``), else rounded.

    The dataset is built in a temporary sibling of ``root`` and renamed into place by :meth:`close`
    (see :mod:`geovla_core.atomic`): an error or Ctrl-C inside the ``with`` block leaves no dataset (or
    the old one, untouched); ``overwrite`` replaces an earlier dataset completely."""

    def __init__(self, root: str | Path, camera: CameraConfig, *, overwrite: bool = False,
                 info: Mapping[str, Any] | None = None, exact_floats: bool = False) -> None:
        from geovla_core.atomic import AtomicDir

        self.root = Path(root)
        self._out = AtomicDir(self.root, overwrite=overwrite, owned=(MANIFEST, RECORDS, IMAGE_DIR),
                              what="scene dataset")
        self._dir = self._out.path
        (self._dir / IMAGE_DIR).mkdir()
        self.camera = camera
        self.info = dict(info or {})
        self.exact_floats = bool(exact_floats)
        self._fh = open(self._dir / RECORDS, "w", encoding="utf-8")
        self._summaries: list[dict[str, str]] = []
        self._tokens: set[str] = set()

    def add(self, scene: Scene, *, image_bytes: bytes | None = None, image_suffix: str = ".jpg") -> None:
        """Append ``scene``; its image is written as PNG, or, with ``image_bytes`` (a recorded camera
        file, e.g. a NAVSIM JPEG), as those bytes unchanged under ``front/<token><image_suffix>``."""
        if scene.image is None:
            raise DatasetError(f"scene {scene.token}: has no image to write")
        if scene.token in self._tokens:
            raise DatasetError(f"scene {scene.token}: duplicate token")
        if any(c in scene.token for c in "/\\") or scene.token.startswith("."):
            raise DatasetError(f"scene token {scene.token!r} is not a safe file name")
        self._tokens.add(scene.token)
        if image_bytes is not None:
            if image_suffix.lower() not in (".jpg", ".jpeg", ".png"):
                raise DatasetError(f"scene {scene.token}: image suffix {image_suffix!r} is not .jpg, .jpeg or .png")
            rel = f"{IMAGE_DIR}/{scene.token}{image_suffix.lower()}"
            (self._dir / rel).write_bytes(image_bytes)
        else:
            rel = f"{IMAGE_DIR}/{scene.token}.png"
            Image.fromarray(scene.image).save(self._dir / rel, compress_level=1)
        self._fh.write(json.dumps(scene.to_record(rel, exact=self.exact_floats), separators=(",", ":")) + "\n")
        self._summaries.append({"token": scene.token, "split": scene.split, "map": scene.map_ref.name,
                                "kind": scene.kind, "command": scene.command.name.lower(),
                                "scenario": scene.scenario})

    def close(self) -> dict[str, Any]:
        """Write the manifest and move the complete dataset into place."""
        self._fh.close()
        s = self._summaries
        count = lambda key: dict(sorted(Counter(r[key] for r in s).items()))  # noqa: E731
        manifest = {
            "format": FORMAT, "format_version": FORMAT_VERSION, "num_scenes": len(s),
            "floats": "exact" if self.exact_floats else "rounded",
            "camera": self.camera.to_dict(),
            "counts": {"command": count("command"), "map": count("map"), "kind": count("kind"),
                       "scenario": count("scenario"), "split": count("split")},
            **self.info,
            "records": s,
        }
        (self._dir / MANIFEST).write_text(json.dumps(manifest, indent=1), encoding="utf-8")
        self._out.commit()
        return manifest

    def abort(self) -> None:
        """Drop everything written so far (the target keeps its earlier content, if any)."""
        self._fh.close()
        self._out.abort()

    def __enter__(self) -> "DatasetWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.abort()  # an interrupted build must never look like a complete, smaller dataset
        elif not self._out.done:
            self.close()


def _get(rec: Mapping[str, Any], key: str, where: str, kinds: type | tuple = object) -> Any:
    if not isinstance(rec, Mapping) or key not in rec:
        raise DatasetError(f"{where}: missing field '{key}'")
    v = rec[key]
    if not isinstance(v, kinds):
        raise DatasetError(f"{where}: field '{key}' has type {type(v).__name__}")
    return v


def record_to_scene(rec: Mapping[str, Any], where: str, root: Path | None = None, load_image: bool = True) -> Scene:
    """Build and validate a :class:`Scene` from one JSON record; ``where`` is ``"file:line"``."""
    field = "?"
    try:
        field = "map"
        m = _get(rec, "map", where, Mapping)
        map_ref = MapRef(str(_get(m, "path", f"{where}: map", str)), str(_get(m, "name", f"{where}: map", str)))
        field = "expert"
        expert = Trajectory.from_dict(_get(rec, "expert", where, Mapping), where=f"{where}: field 'expert'")
        field = "ego_state"
        es = _get(rec, "ego_state", where, Mapping)
        ego_state = EgoState(tuple(_get(es, "velocity", where, list)), tuple(_get(es, "acceleration", where, list)))
        field = "agents"
        agents = AgentTracks.from_dict(_get(rec, "agents", where, Mapping))
        field = "past_agents"
        pa = rec.get("past_agents")  # optional: datasets built before it was stored lack it
        past_agents = None if pa is None else AgentTracks.from_dict(_get(rec, "past_agents", where, Mapping))
        field = "route"
        r = rec.get("route")
        route = None if r is None else Route.from_dict(r)
        field = "command"
        command = Command.parse(_get(rec, "command", where, (str, int)))
        image = None
        field = "image"
        img_rel = rec.get("image")
        if load_image and root is not None:
            if not isinstance(img_rel, str) or not img_rel:
                raise DatasetError(f"{where}: field 'image' must be a relative path inside the dataset")
            image = _read_image(root, img_rel, rec.get("image_shape"), where)
        field = "scene"
        return Scene(
            token=str(_get(rec, "token", where, str)), kind=str(_get(rec, "kind", where, str)), map_ref=map_ref,
            ego_pose=_get(rec, "ego_pose", where, list), history=_get(rec, "history", where, list),
            ego_state=ego_state, command=command, expert=expert, agents=agents, route=route,
            scenario=str(rec.get("scenario", "unknown")), image=image, split=str(rec.get("split", "train")),
            meta=dict(rec.get("meta") or {}), past_agents=past_agents,
        )
    except DatasetError:
        raise
    except (GeovlaError, KeyError, TypeError, ValueError) as exc:
        msg = str(exc).strip("'\"")
        raise DatasetError(f"{where}: field '{field}': {msg}") from None


def _load_front(root: Path, rel: Any, shape: Any, where: str, i: int) -> np.ndarray:
    if not isinstance(rel, str) or not rel:
        raise DatasetError(f"{where}: scene {i} has no front image")
    return _read_image(root, rel, shape, where)


def _read_image(root: Path, rel: str, shape: Any, where: str) -> np.ndarray:
    base = root.resolve()
    path = (root / rel).resolve()
    if Path(rel).is_absolute() or not path.is_relative_to(base):
        raise DatasetError(f"{where}: field 'image': path {rel!r} escapes the dataset root {root}")
    if not path.is_file():
        raise DatasetError(f"{where}: field 'image': missing image file {path}")
    try:
        with Image.open(path) as im:
            img = np.asarray(im.convert("RGB"))
    except OSError as exc:
        raise DatasetError(f"{where}: field 'image': cannot read {path}: {exc}") from None
    if shape is not None and list(img.shape) != list(shape):
        raise DatasetError(f"{where}: field 'image': {path} has shape {list(img.shape)}, record says {list(shape)}")
    return img


class SceneDataset:
    """Lazy, indexable view of a scene dataset directory.

    ``split`` keeps only records of that split (``"train"`` or ``"holdout"``, see the builder's
    ``holdout`` maps); ``load_images=False`` skips the PNGs (e.g. for Geo-QA over maps only).
    ``ds[i]`` is a :class:`SceneSample`; :meth:`scene` gives just the :class:`Scene`.
    """

    def __init__(self, root: str | Path, split: str | None = None, *, load_images: bool = True) -> None:
        from geovla_core.atomic import check_complete

        self.root = Path(root)
        check_complete(self.root, "scene dataset")
        mpath = self.root / MANIFEST
        if not mpath.is_file():
            raise DatasetError(f"{self.root}: not a scene dataset (no {MANIFEST})")
        try:
            self.manifest = json.loads(mpath.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{mpath}: line {exc.lineno}: invalid JSON ({exc.msg})") from None
        if self.manifest.get("format") != FORMAT:
            raise DatasetError(f"{mpath}: field 'format' is {self.manifest.get('format')!r}, expected {FORMAT!r}")
        if self.manifest.get("format_version") != FORMAT_VERSION:
            raise DatasetError(f"{mpath}: field 'format_version' is {self.manifest.get('format_version')!r}, "
                               f"this geovla reads version {FORMAT_VERSION}")
        self.camera = CameraConfig.from_dict(self.manifest.get("camera"))
        self.records_path = self.root / RECORDS
        if not self.records_path.is_file():
            raise DatasetError(f"{self.root}: missing {RECORDS}")
        offsets = []
        pos = 0
        with open(self.records_path, "rb") as fh:
            for line in fh:
                if line.strip():
                    offsets.append(pos)
                pos += len(line)
        summaries = self.manifest.get("records", [])
        if len(summaries) != len(offsets):
            raise DatasetError(f"{mpath}: field 'records' lists {len(summaries)} scenes but {RECORDS} has {len(offsets)}")
        keep = [i for i, r in enumerate(summaries) if split is None or r.get("split") == split]
        self._lines = keep  # line numbers (0-based) of the kept records
        self._offsets = offsets
        self.summaries = [summaries[i] for i in keep]
        self.load_images = load_images
        self.input_frames: tuple[float, ...] = CURRENT_FRAME
        self._frames_who = "the planner"  # who reads the frames, for error messages

    def with_input_frames(self, frames: Sequence[float], who: str = "the planner") -> "SceneDataset":
        """This dataset (a shallow copy) whose samples' inputs carry the front images at ``frames`` (a planner's
        ``input_frames``), the earlier ones rendered from each scene's past agents and ego history with the
        dataset's camera (:func:`geovla_core.scenes.input_frames.with_input_frames`); ``self`` for the current
        image only."""
        frames = check_input_frames(frames, who)
        if frames == self.input_frames:
            return self
        view = copy.copy(self)
        view.input_frames, view._frames_who = frames, who
        return view

    def __len__(self) -> int:
        return len(self._lines)

    @property
    def exact_floats(self) -> bool:
        """Whether the records hold their floats at full precision (manifest ``floats: exact``)."""
        return self.manifest.get("floats") == "exact"

    def _record(self, i: int) -> tuple[dict, str]:
        if not -len(self) <= i < len(self):
            raise IndexError(f"scene index {i} out of range for {len(self)} scenes")
        line = self._lines[i]
        with open(self.records_path, "rb") as fh:
            fh.seek(self._offsets[line])
            raw = fh.readline()
        where = f"{self.records_path}:{line + 1}"
        try:
            rec = json.loads(raw)
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{where}: invalid JSON ({exc.msg} at column {exc.colno})") from None
        if not isinstance(rec, dict):
            raise DatasetError(f"{where}: a record must be a JSON object")
        return rec, where

    def image_path(self, i: int) -> Path | None:
        """The front-image file of scene ``i`` inside the dataset (None when the record names none)."""
        rec, where = self._record(i)
        rel = rec.get("image")
        if not isinstance(rel, str) or not rel or Path(rel).is_absolute():
            return None
        path = (self.root / rel).resolve()
        return path if path.is_relative_to(self.root.resolve()) else None

    def scene_and_image(self, i: int) -> tuple[Scene, Path | None, Callable[[], np.ndarray]]:
        """Scene ``i`` without its image, its image file (as :meth:`image_path`) and a loader of the image,
        from one read of the record (reading the record again per image costs more than the image)."""
        rec, where = self._record(i)
        scene = record_to_scene(rec, where, self.root, False)
        rel = rec.get("image")
        path = None
        if isinstance(rel, str) and rel and not Path(rel).is_absolute():
            path = (self.root / rel).resolve()
            path = path if path.is_relative_to(self.root.resolve()) else None

        # a picklable loader that holds what it reads, not the whole record (a Geo-QA build keeps one per
        # scene, and on workers it travels between processes)
        return scene, path, functools.partial(_load_front, self.root, rel, rec.get("image_shape"), where, i)

    def scene(self, i: int, *, load_image: bool | None = None) -> Scene:
        rec, where = self._record(i)
        return record_to_scene(rec, where, self.root, self.load_images if load_image is None else load_image)

    def __getitem__(self, i: int) -> SceneSample:
        sc = self.scene(i, load_image=True)
        inp = sc.planning_input()
        if self.input_frames != CURRENT_FRAME:
            from .input_frames import with_input_frames

            inp = with_input_frames(inp, sc, self.input_frames, self.camera, self._frames_who)
        return SceneSample(inp, sc.expert, sc)

    def __iter__(self) -> Iterator[SceneSample]:
        for i in range(len(self)):
            yield self[i]
