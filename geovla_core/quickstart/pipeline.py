"""``geovla quickstart``: the whole method end to end on the bundled maps, on a CPU, in minutes.

    maps -> scenes (train maps / held-out maps) -> Geo-QA (train scenes) -> tiny backbone Phi
         -> stage 1 on Geo-QA -> Phi*                                   (once, shared by the planners)
         -> for each planner: stage 2 with Phi (baseline) and with Phi* (Geo-VLA), identical settings
         -> PDM score on two held-out sets -> the paper's Table 1 columns + figures:
            new scenes on the training maps (NAVSIM's protocol: navtest shares navtrain's cities), and
            scenes on maps held out of training entirely (a harder, cross-map test)

This module is one of the two places (with the CLI) where the layers meet; each step calls the
public function of its layer and the registries, never a plugin directly.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from ..atomic import atomic_write_text
from ..errors import ConfigError
from ..jsonout import dumps
from ..plugins import get_registry
from .config import load_quickstart_config  # noqa: F401  (re-exported)
from .report import REFERENCE, Row, format_rows, paired_difference

PLANNER_LABELS = {"recogdrive": "ReCogDrive", "dynvla": "DynVLA", "template": "Template MLP"}


@dataclass
class QuickstartResult:
    """``rows``: the held-out maps' table; ``same_map_rows``: new scenes on the training maps (empty if off)."""

    rows: list[Row]
    output_dir: Path
    timings: dict[str, float]
    stage1: dict[str, Any]
    figures: list[Path]
    eval_scenes: int
    same_map_rows: list[Row] = field(default_factory=list)
    same_map_scenes: int = 0

    def table(self) -> str:
        return format_rows(self.rows)

    def same_map_table(self) -> str:
        return format_rows(self.same_map_rows) if self.same_map_rows else ""


class _Clock:
    def __init__(self, log: Callable[[str], None]):
        self.log, self.timings, self._t0 = log, {}, time.perf_counter()

    def step(self, name: str, fn: Callable[[], Any]) -> Any:
        self.log(f"[{time.perf_counter() - self._t0:6.0f}s] {name} ...")
        start = time.perf_counter()
        out = fn()
        self.timings[name] = round(time.perf_counter() - start, 1)
        return out


def _to_dict(node: Any) -> dict[str, Any]:
    from omegaconf import OmegaConf

    return OmegaConf.to_container(node, resolve=True) if node is not None else {}


def build_scenes(cfg: Any, out: Path) -> dict[str, Any]:
    from tqdm.auto import tqdm

    from ..scenes.build import BuildConfig, build_dataset

    build = BuildConfig(n=int(cfg.scenes.n), seed=int(cfg.seed), holdout=list(cfg.scenes.holdout),
                        workers=int(cfg.scenes.get("workers", 1)),
                        include_logged=bool(cfg.scenes.get("include_logged", True)))
    with tqdm(total=build.n, desc="scenes", unit="scene") as bar:
        manifest = build_dataset(build, out, overwrite=True, progress=bar.update)
    return manifest


def build_same_map_scenes(cfg: Any, out: Path) -> dict[str, Any]:
    """New generated scenes on the training maps (another seed, no logged traffic, none trained on)."""
    from tqdm.auto import tqdm

    from ..scenes.build import BuildConfig, build_dataset

    n = int(cfg.eval.same_map_scenes)
    build = BuildConfig(n=n, seed=int(cfg.seed) + 1, holdout=list(cfg.scenes.holdout), include_logged=False,
                        skip_holdout=True, token_tag="eval", workers=int(cfg.scenes.get("workers", 1)))
    with tqdm(total=n, desc="scenes (training maps, held out)", unit="scene") as bar:
        return build_dataset(build, out, overwrite=True, progress=bar.update)


def build_geoqa(cfg: Any, scenes_dir: Path, out: Path) -> Any:
    from tqdm.auto import tqdm

    from ..qa.build import build_dataset
    from ..qa.dataset import GeoQADataset
    from ..qa.sources import scenes_from_dataset

    qa_scenes = scenes_from_dataset(scenes_dir, split="train")
    build_dataset(qa_scenes, out, int(cfg.qa.n), kind=str(cfg.qa.kind), seed=int(cfg.seed), progress=tqdm,
                  overwrite=True)
    return GeoQADataset(out)


def tokenizer_corpus(scenes_dir: Path, n: int, seed: int) -> list[str]:
    """The texts the tiny backbone's tokenizer is trained on: ``n`` static and ``n`` dynamic Geo-QA
    questions and answers from their own seeded draw, so the baseline backbone (its vocabulary
    included) does not change with the Geo-QA set used by stage 1 (``qa.n``, ``qa.kind``)."""
    from ..qa.build import build_records, select_generators
    from ..qa.sampling import balanced_samples
    from ..qa.sources import scenes_from_dataset
    from ..seeding import derive_seed

    qa_scenes = scenes_from_dataset(scenes_dir, split="train")
    texts: list[str] = []
    for kind in ("static", "dynamic"):
        samples = balanced_samples(qa_scenes, select_generators(kind), n, derive_seed(seed, "tokenizer", kind))
        records = build_records(samples, kind)
        texts += [r.question for r in records] + [r.answer for r in records]
    return texts


def make_backbone(cfg: Any, corpus: Sequence[str], out: Path) -> Path:
    """Build the tiny random backbone once and save it: every condition loads its own copy from here."""
    factory = get_registry("backbone").get(str(cfg.backbone.name))
    tiny = {**_to_dict(cfg.backbone.tiny), "corpus": list(corpus), "out_dir": str(out)}
    factory({"tiny": tiny})
    return out


def load_backbone(cfg: Any, directory: Path) -> Any:
    return get_registry("backbone").get(str(cfg.backbone.name))({"pretrained": str(directory)})


def _json_rows(rows: list[Row]) -> list[dict[str, Any]]:
    """Rows for results.json: the summary, L2, and PDMS minus constant velocity with its 95 % paired CI."""
    ref = next((r for r in rows if r.method == REFERENCE), None)
    out = []
    for r in rows:
        item: dict[str, Any] = {"method": r.method, **r.summary, "l2": r.l2}
        if ref is not None and r is not ref:
            d, lo, hi = paired_difference(r, ref)
            item["pdms_minus_constant_velocity"] = {"mean": d, "ci95": [lo, hi]}
        out.append(item)
    return out


def run_quickstart(cfg: Any, log: Callable[[str], None] = print) -> QuickstartResult:
    """Run every step; returns the table rows (what the run measured) and where everything was written."""
    from ..recipe.stage1 import pretrain
    from ..seeding import derive_seed, isolated_rng
    from ..recipe.stage2 import finetune
    from ..scenes.dataset import SceneDataset
    from .evaluation import Evaluator, pick_eval_indices
    from .figures import draw_turning_figures

    out = Path(str(cfg.output_dir)).resolve()
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("results.json", "table.txt"):  # results.json marks a finished run: written last
        (out / stale).unlink(missing_ok=True)
    clock = _Clock(log)

    scenes_dir = out / "scenes"
    manifest = clock.step("building planning scenes on the bundled maps", lambda: build_scenes(cfg, scenes_dir))
    train = SceneDataset(scenes_dir, split="train")
    holdout = SceneDataset(scenes_dir, split="holdout")
    if len(train) == 0 or len(holdout) == 0:
        raise ConfigError(f"quickstart needs training and held-out scenes; got {len(train)} and {len(holdout)} "
                          f"(scenes.holdout = {list(cfg.scenes.holdout)})")
    log(f"  {len(train)} training scenes, {len(holdout)} held-out scenes; commands {manifest['counts'].get('command')}")

    same = None
    if int(cfg.eval.get("same_map_scenes", 0)) > 0:
        clock.step("building held-out scenes on the training maps",
                   lambda: build_same_map_scenes(cfg, out / "scenes_same_maps"))
        same = SceneDataset(out / "scenes_same_maps", split="train")

    qa = clock.step("building Geo-QA from the training scenes", lambda: build_geoqa(cfg, scenes_dir, out / "geoqa"))
    corpus = tokenizer_corpus(scenes_dir, int(cfg.backbone.get("tokenizer_corpus", 500)), int(cfg.seed))
    base_dir = clock.step("building the tiny backbone", lambda: make_backbone(cfg, corpus, out / "backbone"))

    def stage1() -> Any:
        settings = _to_dict(cfg.pretrain)
        settings.setdefault("seed", derive_seed(int(cfg.seed), "stage1"))
        return pretrain(load_backbone(cfg, base_dir), qa, settings, out / "stage1")

    s1 = clock.step("stage 1: geometry-aware pretraining on Geo-QA", stage1)
    stage1_info = {"before": s1.eval_before, "after": s1.eval_after, "steps": s1.steps,
                   "trainable_parameters": s1.trainable_parameters}
    log(f"  retrieval / QA loss before {s1.eval_before} after {s1.eval_after}")

    eval_idx = pick_eval_indices(len(holdout), int(cfg.eval.max_scenes), int(cfg.seed))
    evaluator = clock.step("preparing the held-out scenes for scoring", lambda: Evaluator(holdout, eval_idx, out))
    rows = clock.step("scoring the expert and constant-velocity rows", evaluator.reference_rows)
    same_eval, same_rows = None, []
    if same is not None:
        same_idx = list(range(len(same)))  # built for scoring only: all of them
        same_eval = Evaluator(same, same_idx, out / "eval_same_maps")
        same_rows = clock.step("scoring the reference rows on the training maps' held-out scenes", same_eval.reference_rows)
    predictions: dict[str, dict[str, Any]] = {}
    blank_rows = bool(cfg.eval.get("blank_image_rows", False))
    blank_table: list[Any] = []  # the planners again, every camera image replaced by uniform gray
    for name, planner_cfg in _to_dict(cfg.planners).items():
        label = PLANNER_LABELS.get(name, name)
        for condition, backbone_dir in (("baseline", base_dir), ("geovla", s1.merged_dir)):
            method = label if condition == "baseline" else f"{label} + Geo-VLA"

            def run(name=name, planner_cfg=planner_cfg, condition=condition, backbone_dir=backbone_dir, method=method):
                # each planner's own generator, the same for its two conditions: they differ only in the backbone
                row_seed = derive_seed(int(cfg.seed), "stage2", name)
                with isolated_rng(row_seed):
                    planner = get_registry("planner").get(name)({**planner_cfg, "backbone": load_backbone(cfg, backbone_dir)})
                fine = _to_dict(cfg.finetune)
                fine.setdefault("seed", row_seed)
                fine.setdefault("cache", {})["dir"] = str(out / "feature_cache" / condition)
                result = finetune(planner, train, fine, out / "stage2" / f"{name}_{condition}")
                with isolated_rng(derive_seed(row_seed, "eval")):  # any sampling at inference: seeded too
                    row, preds = evaluator.evaluate_planner(method, result.planner)
                    blank = evaluator.evaluate_planner(f"{method} (blank image)", result.planner, blank=True)[0] \
                        if blank_rows else None
                    same_row = same_eval.evaluate_planner(method, result.planner)[0] if same_eval is not None else None
                return row, preds, blank, same_row

            row, preds, blank, same_row = clock.step(f"stage 2 + scoring: {method}", run)
            rows.append(row)
            if same_row is not None:
                same_rows.append(same_row)
            predictions[method] = preds
            if blank is not None:
                blank_table.append(blank)
    rows += blank_table
    figures = clock.step("drawing bird's-eye figures of turning scenes",
                         lambda: draw_turning_figures(holdout, eval_idx, predictions, out / "figures",
                                                      int(cfg.eval.figures)))
    result = QuickstartResult(rows, out, clock.timings, stage1_info, figures, len(eval_idx), same_rows,
                              len(same_eval.indices) if same_eval is not None else 0)
    text = result.table() + "\n"
    if same_rows:
        text = (f"New scenes on the training maps ({result.same_map_scenes}):\n{result.same_map_table()}\n\n"
                f"Maps held out of training ({result.eval_scenes} scenes):\n{text}")
    atomic_write_text(out / "table.txt", text)
    atomic_write_text(out / "results.json", dumps({
        "rows": _json_rows(rows), "same_map_rows": _json_rows(same_rows),
        "timings_s": clock.timings, "stage1": stage1_info, "eval_scenes": len(eval_idx),
        "same_map_eval_scenes": result.same_map_scenes,
        "figures": [str(p) for p in figures],
    }, indent=2, default=float) + "\n")
    return result
