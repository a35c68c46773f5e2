"""Scenes from recorded datasets through the registered scene sources (hook
``geovla_register_scene_sources``): :class:`RecordedScene` and :func:`build_from_source`, which writes
them as a scene dataset (:mod:`geovla_core.scenes.dataset`), camera files kept byte for byte."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from geovla_core.errors import DatasetError

from .camera import CameraConfig
from .dataset import DatasetWriter
from .scene import Scene

__all__ = ["RecordedScene", "build_from_source", "get_scene_source"]


@dataclass(frozen=True)
class RecordedScene:
    """A scene from a recorded dataset: ``scene.image`` decoded, ``image_bytes`` the camera file as
    recorded (written unchanged when given), ``image_suffix`` its file suffix."""

    scene: Scene
    image_bytes: bytes | None = None
    image_suffix: str = ".jpg"


def get_scene_source(name: str) -> Any:
    """The registered scene source ``name`` (an error listing the known ones otherwise)."""
    from geovla_core.plugins import get_registry

    return get_registry("scene_source").get(name)


def build_from_source(source: str, out: str | Path, *, data: str | Path, split: str, maps: str | Path | None = None,
                      overwrite: bool = False, progress: Callable[[int], None] | None = None,
                      **options: Any) -> dict[str, Any]:
    """Write every scene the source ``source`` reads from ``data`` / ``split`` as a scene dataset in
    ``out``; returns the manifest. :class:`DatasetWriter` builds it aside and moves it into place when
    complete, so ``out`` is readable only once every scene is in. Recorded data is stored losslessly (floats at
    full precision, manifest ``floats: exact``): a NAVSIM scene read back scores exactly as the one built."""
    src = get_scene_source(source)
    writer = None
    shape = None
    try:
        for rec in src.scenes(Path(data), split, maps, **options):
            img = rec.scene.image
            if img is None:
                raise DatasetError(f"scene source {source!r}: scene {rec.scene.token} has no image")
            if writer is None:
                shape = img.shape
                writer = DatasetWriter(out, CameraConfig(height=int(img.shape[0]), width=int(img.shape[1])),
                                       overwrite=overwrite, exact_floats=True,
                                       info={"source": source, "data": str(Path(data).resolve()), "split": split,
                                             "maps": None if maps is None else str(Path(maps).resolve())})
            if img.shape != shape:
                raise DatasetError(f"scene {rec.scene.token}: front image {img.shape[:2]} differs from the "
                                   f"dataset's {shape[:2]} (one camera size per dataset)")
            writer.add(rec.scene, image_bytes=rec.image_bytes, image_suffix=rec.image_suffix)
            if progress is not None:
                progress(1)
        if writer is None:
            raise DatasetError(f"{data}: the {source} source found no scenes in split {split!r}")
        manifest = writer.close()
    except BaseException:
        if writer is not None and not writer._out.done:
            writer.abort()  # nothing half-written stays behind
        raise
    return manifest
