"""Building a Geo-QA dataset directory from scenes::

    OUT/geo_qa.jsonl              one record a line (paper appendix B)
    OUT/map_qa_images/<token>.jpg the scene's front image (one file per scene, shared by its samples)
    OUT/build_info.json           kind, seed, requested size, generators, counts per category

The directory is built in a temporary sibling and renamed into place at the end
(:mod:`geovla_core.atomic`): a failed build leaves nothing (no partial ``map_qa_images/``), and
``overwrite`` replaces an earlier dataset completely.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

from ..atomic import AtomicDir, prepare_target
from ..errors import ConfigError, DatasetError, GeovlaError
from .categories import ID_PREFIX, builtin_categories
from .records import IMAGE_DIR, RECORDS_FILE, QARecord, read_records, write_records
from .sampling import Sample, draw_samples
from .scan import (JPEG_QUALITY, SceneFacts, ScanTask, encode_chunk, encode_jpeg, fact_based, link_or_copy, plan_chunks,
                   scan_chunk, scan_scene, select_generators)
from .scene import QAScene

__all__ = ["BuildResult", "select_generators", "build_records", "iter_records", "build_dataset", "build_from_scene_dataset",
           "auto_workers", "JPEG_QUALITY"]

SCAN_CHUNK = 128  # scenes per executor task: large enough that a task's overhead is noise
IMAGE_CHUNK = 256
BUILD_INFO = "build_info.json"
OWNED = (RECORDS_FILE, IMAGE_DIR, BUILD_INFO)  # what marks a directory as a Geo-QA dataset of ours
# workers="auto" starts a worker per this many scenes at most: below it, a worker's start (fork, loading its
# maps) costs about what it saves (docs/experiments/2026-12-24-perf.md)
SCENES_PER_WORKER = 256


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the platform has one)."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def auto_workers(n_scenes: int, cpus: int | None = None) -> int:
    """The worker count of ``workers="auto"`` for a build over ``n_scenes`` scenes: one per available CPU,
    at most one per :data:`SCENES_PER_WORKER` scenes, at least one (a tiny build runs in this process)."""
    cpus = available_cpus() if cpus is None else int(cpus)
    return max(1, min(cpus, int(n_scenes) // SCENES_PER_WORKER))


def _resolve_workers(workers: int | str, n_scenes: int) -> int:
    if workers == "auto":
        return auto_workers(n_scenes)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be a positive integer or 'auto', got {workers!r}")
    return workers


@dataclass(frozen=True)
class BuildResult:
    """What a build wrote; ``records`` are read back from ``out`` when first asked for (a large build
    does not keep them in memory)."""

    out: Path
    counts: dict[str, int]
    images: int
    workers: int = 1  # worker processes the per-scene work ran on (the output does not depend on it)

    @cached_property
    def records(self) -> list[QARecord]:
        return read_records(self.out, check_images=False)


def build_records(samples: Sequence[Sample], kind: str) -> list[QARecord]:
    return list(iter_records(samples, kind))


def iter_records(samples: Iterable[Sample], kind: str) -> Iterator[QARecord]:
    prefix = ID_PREFIX[kind]
    for i, s in enumerate(samples):
        yield QARecord(
            id=f"{prefix}_{i:06d}", image=f"{IMAGE_DIR}/{s.scene.token}.jpg", category=s.category,
            question=s.pair.question, answer=s.pair.answer, truth=dict(s.pair.truth),
            extra={"scene": s.scene.token, "generator": s.generator},
        )


def _image_source(scene: QAScene) -> tuple[str, Any]:
    if isinstance(scene.image, (str, Path)) and Path(scene.image).suffix.lower() in (".jpg", ".jpeg"):
        return ("link", scene.image)
    return ("encode", scene.image)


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
    :func:`build_from_scene_dataset` builds the same dataset from a scene dataset directory, on workers.
    """
    builtin_categories(kind)  # validates kind
    out = Path(out)
    prepare_target(out, overwrite=overwrite, owned=OWNED, what="Geo-QA dataset")
    groups = select_generators(kind, generators)
    if not scenes:
        raise DatasetError("no scenes to build Geo-QA from")
    facts = [scan_scene(s, i, groups, seed, _image_source(s), keep_facts=False) for i, s in enumerate(scenes)]
    samples = _draw(facts, groups, n, seed, progress, resolve=lambda i, gen: scenes[i])
    return _finish(out, overwrite, samples, groups, kind, progress, None,
                   {"kind": kind, "seed": seed, "n": n, "scenes": len(scenes)})


def build_from_scene_dataset(
    scenes_dir: str | Path,
    out: str | Path,
    n: int,
    *,
    split: str | None = "train",
    limit: int | None = None,
    kind: str = "static",
    seed: int = 0,
    generators: Sequence[str] | None = None,
    executor: str = "local",
    workers: int | str = 1,
    progress: Callable[..., Any] | None = None,
    overwrite: bool = False,
) -> BuildResult:
    """:func:`build_dataset` over the scenes of a planning-scene dataset directory, byte for byte, with
    the per-scene work (map queries, JPEG encoding) on an executor (:mod:`geovla_core.executors`):
    ``local`` with ``workers`` processes (``"auto"``: :func:`auto_workers` of the scenes used), or ``ray``.
    Memory holds each scene's facts, not the scenes."""
    from ..executors import get_executor
    from ..scenes.dataset import SceneDataset
    from .scan import load_qa_scene

    builtin_categories(kind)
    out = Path(out)
    prepare_target(out, overwrite=overwrite, owned=OWNED, what="Geo-QA dataset")
    groups = select_generators(kind, generators)
    ds = SceneDataset(scenes_dir, split=split, load_images=False)
    total = len(ds) if limit is None else min(int(limit), len(ds))
    if total <= 0:
        raise DatasetError(f"{scenes_dir}: no scenes" + (f" in split {split!r}" if split else ""))
    workers = _resolve_workers(workers, total)
    names = tuple(generators) if generators else None
    step = max(1, min(SCAN_CHUNK, math.ceil(total / (4 * max(1, workers)))))
    maps = [str(r.get("map", "")) for r in ds.summaries[:total]]
    tasks = [ScanTask(str(Path(scenes_dir)), split, chunk, kind, names, int(seed))
             for chunk in plan_chunks(maps, workers, step)]
    with get_executor(executor, workers, affinity=True) as ex:
        bar = progress(total=total, desc="scenes", unit="scene") if progress is not None else None
        facts: list[SceneFacts] = []
        try:
            for chunk in _unwrap(ex.map(scan_chunk, tasks)):
                facts.extend(chunk)
                if bar is not None:
                    bar.update(len(chunk))
        finally:  # closed on an error too, so the one-line error starts on its own line
            if bar is not None:
                bar.close()
        facts.sort(key=lambda f: f.index)
        last: dict[int, QAScene] = {}

        def resolve(i: int, gen: Any) -> Any:  # a plugin generator that reads the scene itself
            if fact_based(gen):
                return facts[i]
            if i not in last:
                last.clear()
                last[i] = load_qa_scene(ds, i)[0]
            return last[i]

        samples = _draw(facts, groups, n, seed, progress, resolve=resolve)
        pool = None if executor == "local" and workers <= 1 else ex
        result = _finish(out, overwrite, samples, groups, kind, progress, pool,
                         {"kind": kind, "seed": seed, "n": n, "scenes": total})
        return dataclasses.replace(result, workers=workers)


def _unwrap(results: Iterable[Any]) -> Iterator[Any]:
    """Results of an executor; an error raised on a worker comes back as the error it was (Ray wraps it)."""
    try:
        yield from results
    except Exception as exc:  # noqa: BLE001 - only to unwrap a remote GeovlaError
        cause = getattr(exc, "cause", None)  # Ray's RayTaskError (itself also a subclass of the cause's type)
        if isinstance(cause, GeovlaError) and cause is not exc:
            raise cause from None
        raise


def _draw(facts: list[SceneFacts], groups, n: int, seed: int, progress, resolve) -> list[Sample]:
    eligible = {cat: [f.index for f in facts if f.eligible[k]] for k, cat in enumerate(groups)}
    return draw_samples(facts, eligible, groups, n, seed, resolve=resolve, progress=progress)


def _finish(out: Path, overwrite: bool, samples: list[Sample], groups, kind: str, progress, pool,
            info: dict) -> BuildResult:
    with AtomicDir(out, overwrite=overwrite, owned=OWNED, what="Geo-QA dataset") as tmp:
        by_token = {s.scene.token: s.scene.image for s in samples}
        _write_images(tmp.path / IMAGE_DIR, by_token, progress, pool)
        write_records(tmp.path / RECORDS_FILE, iter_records(samples, kind))
        counts = dict.fromkeys(groups, 0)
        for s in samples:
            counts[s.category] += 1
        info = {**info, "images": len(by_token),
                "generators": {c: [name for name, _ in g] for c, g in groups.items()}, "counts": counts}
        (tmp.path / BUILD_INFO).write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    return BuildResult(out, counts, len(by_token))


def _write_images(image_dir: Path, sources: dict[str, tuple[str, Any]], progress, pool) -> None:
    """One JPEG per scene: recorded JPEGs hard-linked, other images encoded (on ``pool``'s workers, or on
    a few threads here: PNG decoding and JPEG encoding release the GIL)."""
    image_dir.mkdir(parents=True, exist_ok=True)
    bar = progress(total=len(sources), desc="images", unit="image") if progress is not None else None
    try:
        _link_and_encode(image_dir, sources, bar, pool)
    finally:  # closed on an error too, so the one-line error starts on its own line
        if bar is not None:
            bar.close()


def _link_and_encode(image_dir: Path, sources: dict[str, tuple[str, Any]], bar, pool) -> None:
    encode: list[tuple[str, Any]] = []
    for token, (how, src) in sources.items():
        if how == "link":
            link_or_copy(src, image_dir / f"{token}.jpg", token)
            if bar is not None:
                bar.update(1)
        else:
            encode.append((token, src))

    def done(token: str, data: bytes) -> None:
        (image_dir / f"{token}.jpg").write_bytes(data)
        if bar is not None:
            bar.update(1)

    if pool is None:
        with ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1)) as threads:
            for (token, _), data in zip(encode, threads.map(lambda ts: encode_jpeg(*ts), encode)):
                done(token, data)
    else:
        step = max(1, min(IMAGE_CHUNK, math.ceil(len(encode) / (4 * getattr(pool, "workers", 2)))))
        chunks = [encode[a:a + step] for a in range(0, len(encode), step)]
        for chunk, datas in zip(chunks, _unwrap(pool.map(encode_chunk, chunks))):
            for (token, _), data in zip(chunk, datas):
                done(token, data)
