"""Building a Geo-QA dataset directory from scenes::

    OUT/geo_qa.jsonl              one record a line (paper appendix B)
    OUT/map_qa_images/<token>.jpg the scene's front image (one file per scene, shared by its samples)
    OUT/build_info.json           kind, seed, requested size, generators, counts per category

The directory is built in a temporary sibling and renamed into place at the end
(:mod:`geovla_core.atomic`): a failed build leaves nothing (no partial ``map_qa_images/``), and
``overwrite`` replaces an earlier dataset completely.
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ThreadPoolExecutor
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from PIL import Image

from ..atomic import AtomicDir, prepare_target
from ..errors import DatasetError
from .categories import ID_PREFIX, builtin_categories
from .records import IMAGE_DIR, RECORDS_FILE, QARecord, write_records
from .sampling import Sample, balanced_samples
from .scene import QAScene

__all__ = ["BuildResult", "select_generators", "build_records", "build_dataset"]

JPEG_QUALITY = 92
BUILD_INFO = "build_info.json"
OWNED = (RECORDS_FILE, IMAGE_DIR, BUILD_INFO)  # what marks a directory as a Geo-QA dataset of ours


@dataclass(frozen=True)
class BuildResult:
    out: Path
    records: list[QARecord]
    counts: dict[str, int]
    images: int


def select_generators(kind: str, names: Sequence[str] | None = None) -> dict[str, list[tuple[str, Any]]]:
    """Registered generators grouped by category, in the built-in category order.

    ``names`` picks registered generators by name (e.g. a plugin's LLM-written variant); by default
    every registered generator of ``kind`` is used, several of one category sharing its quota.
    """
    from ..plugins import get_registry

    reg = get_registry("qa_generator")
    entries = [reg.entry(n) for n in names] if names else [e for e in reg if getattr(e.obj, "kind", "static") == kind]
    groups: dict[str, list[tuple[str, Any]]] = {}
    for e in entries:
        gkind = getattr(e.obj, "kind", "static")
        if gkind != kind:
            raise DatasetError(f"generator {e.name!r} is {gkind}, but a {kind} dataset was asked for")
        cat = getattr(e.obj, "category", None)
        if not isinstance(cat, str) or not cat:
            raise DatasetError(f"generator {e.name!r} has no category")
        groups.setdefault(cat, []).append((e.name, e.obj))
    if not groups:
        raise DatasetError(f"no {kind} Geo-QA generators are registered")
    order = {c: i for i, c in enumerate(builtin_categories(kind))}
    return {c: groups[c] for c in sorted(groups, key=lambda c: (order.get(c, len(order)), c))}


def build_records(samples: Sequence[Sample], kind: str) -> list[QARecord]:
    prefix = ID_PREFIX[kind]
    return [
        QARecord(
            id=f"{prefix}_{i:06d}", image=f"{IMAGE_DIR}/{s.scene.token}.jpg", category=s.category,
            question=s.pair.question, answer=s.pair.answer, truth=dict(s.pair.truth),
            extra={"scene": s.scene.token, "generator": s.generator},
        )
        for i, s in enumerate(samples)
    ]


def _write_image(scene: QAScene, target: Path) -> None:
    tmp = target.with_name(target.name + ".tmp")
    if isinstance(scene.image, (str, Path)) and Path(scene.image).suffix.lower() in (".jpg", ".jpeg"):
        # a recorded camera JPEG (NAVSIM's CAM_F0) stays byte for byte: hard-linked where the filesystem
        # allows (no copy at all), else copied
        src = Path(scene.image)
        if not src.is_file():
            raise DatasetError(f"scene {scene.token}: front image {src} is missing")
        try:
            os.link(src, tmp)
        except OSError:
            shutil.copyfile(src, tmp)
    else:
        img = scene.load_image()
        if img is None:
            raise DatasetError(f"scene {scene.token}: has no front image to pair with its Geo-QA samples")
        Image.fromarray(img).save(tmp, format="JPEG", quality=JPEG_QUALITY)
    os.replace(tmp, target)


def build_dataset(
    scenes: Sequence[QAScene],
    out: str | Path,
    n: int,
    *,
    kind: str = "static",
    seed: int = 0,
    generators: Sequence[str] | None = None,
    progress: Callable[..., Any] | None = None,
    overwrite: bool = False,
) -> BuildResult:
    """Sample ``n`` balanced Geo-QA records from ``scenes``, write them and their images under ``out``.

    ``progress`` is a tqdm-like factory (``progress(total=..., desc=...)``) or None for silence;
    ``overwrite`` replaces an earlier Geo-QA dataset in ``out`` (else that is an error).
    """
    builtin_categories(kind)  # validates kind
    out = Path(out)
    prepare_target(out, overwrite=overwrite, owned=OWNED, what="Geo-QA dataset")
    groups = select_generators(kind, generators)
    samples = balanced_samples(scenes, groups, n, seed, progress=progress)
    records = build_records(samples, kind)
    with AtomicDir(out, overwrite=overwrite, owned=OWNED, what="Geo-QA dataset") as tmp:
        counts = _write(tmp.path, samples, records, groups, progress,
                        {"kind": kind, "seed": seed, "n": n, "scenes": len(scenes)})
    return BuildResult(out, records, counts, len({s.scene.token for s in samples}))


def _write(out: Path, samples, records, groups, progress, info: dict) -> dict[str, int]:
    image_dir = out / IMAGE_DIR
    image_dir.mkdir(parents=True, exist_ok=True)
    by_token = {s.scene.token: s.scene for s in samples}
    bar = progress(total=len(by_token), desc="images", unit="image") if progress is not None else None
    # PNG decoding and JPEG encoding release the GIL: a few threads use the cores (same bytes in any order)
    with ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1)) as pool:
        for _ in pool.map(lambda ts: _write_image(ts[1], image_dir / f"{ts[0]}.jpg"), by_token.items()):
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    write_records(out / RECORDS_FILE, records)
    counts = {c: sum(1 for r in records if r.category == c) for c in groups}
    info = {**info, "images": len(by_token),
            "generators": {c: [name for name, _ in g] for c, g in groups.items()}, "counts": counts}
    (out / BUILD_INFO).write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    return counts
