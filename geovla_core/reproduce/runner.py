"""``geovla reproduce``: the paper's Tables 1-3 and the appendix-C probe under one fixed protocol.

    data (once, from data_seed): scenes on the training maps / held-out maps, new scenes on the
         training maps, static and dynamic Geo-QA of equal size, held-out probe Geo-QA
    per training seed s: tiny backbone Phi_s; stage 1 on static Geo-QA -> Phi*_s; on dynamic -> Phi^dyn_s
    runs: (planner, backbone condition, decoder variant, seed) -> stage 2 with identical settings,
          scored on both held-out sets; the probe: each backbone answers held-out Geo-QA by generation

Every run is stored when it finishes (:mod:`.store`): a killed reproduction resumes where it stopped.
Each run draws from its own generator (:func:`geovla_core.seeding.derive_seed`); the baseline and the
other conditions of one planner and seed share the decoder initialisation and batch order, so they
differ only in what the row changes.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ..errors import ConfigError
from ..plugins import get_registry
from ..seeding import derive_seed, isolated_rng
from .report import PLANNER_LABELS
from .store import RunStore

DEFAULT_CONFIG = "reproduce"  # geovla_core/configs/reproduce.yaml (package data)
TABLES = ("table1", "table2", "table3", "probe")
SETS = {"same_map": "new scenes on the training maps", "held_out_maps": "maps held out of training"}
CONDITIONS = ("baseline", "static", "dynamic")
VARIANTS = ("none", "hdmap", "lanes")


def load_protocol(path: str | Path | None = None, overrides: Sequence[str] = ()) -> Any:
    """The protocol (a typed OmegaConf node of :class:`ReproduceConfig`): the bundled ``reproduce.yaml``, an
    optional YAML, dotlist overrides (:func:`geovla_core.config.load_node`); validated."""
    from ..config import load_node
    from .config import ReproduceConfig

    cfg = load_node(ReproduceConfig, DEFAULT_CONFIG, path, overrides=overrides)
    seeds = list(cfg.seeds)
    if not seeds or len(set(seeds)) != len(seeds) or not all(isinstance(s, int) for s in seeds):
        raise ConfigError(f"reproduce config: seeds must be a list of distinct integers, got {seeds}")
    for table in ("table1", "table2", "table3"):
        unknown = [p for p in cfg.tables[table].planners if p not in cfg.planners]
        if unknown:
            raise ConfigError(f"reproduce config: tables.{table}.planners names {unknown[0]!r}, "
                              f"not in planners ({', '.join(cfg.planners)})")
    wrong = [b for b in cfg.tables.probe.backbones if b not in CONDITIONS]
    if wrong:
        raise ConfigError(f"reproduce config: tables.probe.backbones: {wrong[0]!r} is not one of {', '.join(CONDITIONS)}")
    return cfg


def _plain(node: Any) -> Any:
    from omegaconf import OmegaConf

    return OmegaConf.to_container(node, resolve=True)


@dataclass(frozen=True)
class Run:
    planner: str
    condition: str  # backbone: baseline (Phi), static (Phi*), dynamic (stage 1 on dynamic Geo-QA)
    variant: str  # decoder side: none, hdmap, lanes
    seed: int

    @property
    def key(self) -> str:
        return f"{self.planner}-{self.condition}-{self.variant}-s{self.seed}"


def table_runs(table: str, cfg: Any) -> list[tuple[str, list[tuple[str, str]]]]:
    """For each planner of ``table``: its rows as (condition, variant), the baseline first."""
    t = cfg.tables[table]
    if table == "table1":
        rows = [("baseline", "none"), ("static", "none")]
    elif table == "table2":
        rows = [("baseline", "none"), *(("baseline", v) for v in t.variants), ("static", "none")]
    elif table == "table3":
        rows = [("baseline", "none"), ("dynamic", "none"), ("static", "none")]
    else:
        raise ConfigError(f"unknown table {table!r}")
    return [(p, rows) for p in t.planners]


def needed_runs(tables: Sequence[str], cfg: Any) -> list[Run]:
    runs: dict[str, Run] = {}
    for table in tables:
        if table == "probe":
            continue
        for planner, rows in table_runs(table, cfg):
            for seed in cfg.seeds:
                for condition, variant in rows:
                    r = Run(planner, condition, variant, int(seed))
                    runs.setdefault(r.key, r)
    # the decoder-side variants (Table 2 only) last: the other tables need none of them
    return sorted(runs.values(), key=lambda r: r.variant != "none")


class Reproduction:
    """Builds the shared data once, then every run not already stored; see the module docstring."""

    def __init__(self, cfg: Any, log: Callable[[str], None] = print):
        self.cfg, self.log = cfg, log
        self.out = Path(str(cfg.output_dir)).resolve()
        self.store = RunStore(self.out)
        self._evaluators: dict[str, Any] | None = None
        self._data: dict[str, Path] | None = None
        self._qa: dict[str, Any] = {}

    # ------------------------------------------------------------------ shared data
    def data(self) -> dict[str, Path]:
        if self._data is not None:
            return self._data
        from tqdm.auto import tqdm

        from ..qa.build import build_dataset as build_qa
        from ..qa.sources import scenes_from_dataset
        from ..scenes.build import BuildConfig, build_dataset

        cfg, seed = self.cfg, int(self.cfg.data_seed)
        scn = _plain(cfg.scenes)
        holdout = list(scn["holdout"])

        def scenes(d: Path) -> dict:
            with tqdm(total=int(scn["n"]), desc="scenes", unit="scene") as bar:
                build_dataset(BuildConfig(n=int(scn["n"]), seed=seed, holdout=holdout, workers=int(scn.get("workers", 1))),
                              d, overwrite=True, progress=bar.update)
            return {}

        def same_map(d: Path) -> dict:
            n = int(cfg.eval.same_map_scenes)
            with tqdm(total=n, desc="scenes (training maps, held out)", unit="scene") as bar:
                build_dataset(BuildConfig(n=n, seed=seed + 1, holdout=holdout, include_logged=False, skip_holdout=True,
                                          token_tag="eval", workers=int(scn.get("workers", 1))),
                              d, overwrite=True, progress=bar.update)
            return {}

        self.log("data: scenes, Geo-QA (static and dynamic, equal size), probe Geo-QA")
        paths = {"scenes": self.store.artefact("data/scenes", scenes, {"scenes": scn, "seed": seed})}
        paths["same_map"] = self.store.artefact("data/scenes_same_maps", same_map,
                                                {"n": int(cfg.eval.same_map_scenes), "holdout": holdout, "seed": seed + 1})
        train_qa = None
        for kind in ("static", "dynamic"):
            def qa(d: Path, kind=kind) -> dict:
                nonlocal train_qa
                train_qa = train_qa or scenes_from_dataset(paths["scenes"], split="train")
                build_qa(train_qa, d, int(cfg.qa.n), kind=kind, seed=derive_seed(seed, "geoqa", kind), progress=tqdm)
                return {}

            def probe_qa(d: Path, kind=kind) -> dict:
                held = scenes_from_dataset(paths["scenes"], split="holdout")
                build_qa(held, d, int(cfg.qa.probe_n), kind=kind, seed=derive_seed(seed, "probe", kind), progress=tqdm)
                return {}

            paths[f"qa_{kind}"] = self.store.artefact(f"data/geoqa_{kind}", qa, {"n": int(cfg.qa.n), "seed": seed,
                                                                                    "scenes": scn})
            paths[f"probe_{kind}"] = self.store.artefact(f"data/probe_{kind}", probe_qa,
                                                         {"n": int(cfg.qa.probe_n), "seed": seed, "scenes": scn})
        self._data = paths
        return paths

    def qa(self, name: str) -> Any:
        from ..qa.dataset import GeoQADataset

        if name not in self._qa:
            self._qa[name] = GeoQADataset(self.data()[name])
        return self._qa[name]

    # ------------------------------------------------------------------ backbones
    def backbone_dir(self, seed: int) -> Path:
        from ..quickstart.pipeline import tokenizer_corpus

        cfg = self.cfg
        tiny = {**_plain(cfg.backbone.tiny), "seed": derive_seed(seed, "backbone") % 2**31}

        def build(d: Path) -> dict:
            corpus = tokenizer_corpus(self.data()["scenes"], int(cfg.backbone.tokenizer_corpus), int(cfg.data_seed))
            get_registry("backbone").get(str(cfg.backbone.name))({"tiny": {**tiny, "corpus": corpus, "out_dir": str(d)}})
            return {}

        return self.store.artefact(f"backbones/phi-s{seed}", build,
                                   {"name": str(cfg.backbone.name), "tiny": tiny,
                                    "corpus": int(cfg.backbone.tokenizer_corpus), "data_seed": int(cfg.data_seed)})

    def load_backbone(self, directory: Path) -> Any:
        return get_registry("backbone").get(str(self.cfg.backbone.name))({"pretrained": str(directory)})

    def condition_backbone(self, condition: str, seed: int) -> Path:
        """Phi_s (baseline) or the merged backbone of stage 1 on ``condition`` Geo-QA."""
        base = self.backbone_dir(seed)
        if condition == "baseline":
            return base
        from ..recipe.stage1 import pretrain

        settings = {**_plain(self.cfg.pretrain), "seed": derive_seed(seed, "stage1") % 2**31}

        def build(d: Path) -> dict:
            self.log(f"stage 1 on {condition} Geo-QA, seed {seed}")
            res = pretrain(self.load_backbone(base), self.qa(f"qa_{condition}"), settings, d / "run")
            return {"before": res.eval_before, "after": res.eval_after, "steps": res.steps, "merged": str(res.merged_dir)}

        d = self.store.artefact(f"backbones/{condition}-s{seed}", build,
                                {"settings": settings, "qa_n": int(self.cfg.qa.n), "base": str(base)})
        return d / "run" / "merged"

    def stage1_report(self, condition: str, seed: int) -> dict[str, Any]:
        marker = self.out / "backbones" / f"{condition}-s{seed}" / ".complete.json"
        return json.loads(marker.read_text())["info"] if marker.is_file() else {}

    # ------------------------------------------------------------------ scoring
    def evaluators(self) -> dict[str, Any]:
        if self._evaluators is None:
            from ..quickstart.evaluation import Evaluator, pick_eval_indices
            from ..scenes.dataset import SceneDataset

            paths = self.data()
            holdout = SceneDataset(paths["scenes"], split="holdout")
            same = SceneDataset(paths["same_map"], split="train")
            idx = pick_eval_indices(len(holdout), int(self.cfg.eval.held_out_map_scenes), int(self.cfg.data_seed))
            self._evaluators = {"same_map": Evaluator(same, list(range(len(same))), self.out / "eval" / "same_map"),
                                "held_out_maps": Evaluator(holdout, idx, self.out / "eval" / "held_out_maps")}
        return self._evaluators

    def reference_rows(self) -> dict[str, dict[str, Any]]:
        """Expert and constant velocity on both sets (computed once, stored like a run)."""
        key = "reference"
        got = self.store.get(key)
        if got is None:
            got = {}
            for name, ev in self.evaluators().items():
                got[name] = {r.method: _row_json(r) for r in ev.reference_rows()}
            self.store.put(key, got)
        return got

    # ------------------------------------------------------------------ one run
    def fingerprint(self, run: Run) -> dict[str, Any]:
        cfg = self.cfg
        return {"finetune": _plain(cfg.finetune), "planner": _plain(cfg.planners[run.planner]),
                "variant": _plain(cfg.variants[run.variant]) if run.variant != "none" else None,
                "pretrain": _plain(cfg.pretrain) if run.condition != "baseline" else None,
                "backbone": _plain(cfg.backbone), "qa_n": int(cfg.qa.n) if run.condition != "baseline" else None,
                "scenes": _plain(cfg.scenes), "eval": {k: int(cfg.eval[k]) for k in ("held_out_map_scenes", "same_map_scenes")},
                "data_seed": int(cfg.data_seed)}

    def run(self, run: Run) -> dict[str, Any]:
        stored = self.store.get(run.key)
        fp = self.fingerprint(run)
        if stored is not None and stored.get("fingerprint") == fp:
            return stored
        from ..recipe.stage2 import finetune
        from ..scenes.dataset import SceneDataset

        t0 = time.perf_counter()
        backbone_dir = self.condition_backbone(run.condition, run.seed)
        train = SceneDataset(self.data()["scenes"], split="train")
        row_seed = derive_seed(run.seed, "stage2", run.planner) % 2**31
        with isolated_rng(row_seed):
            planner = get_registry("planner").get(run.planner)({**_plain(self.cfg.planners[run.planner]),
                                                                 "backbone": self.load_backbone(backbone_dir)})
            if run.variant != "none":
                from ..variants import add_variant

                planner = add_variant(planner, run.variant, _plain(self.cfg.variants[run.variant]),
                                      [train, *(ev.dataset for ev in self.evaluators().values())])
        fine = {**_plain(self.cfg.finetune), "seed": row_seed}
        fine.setdefault("cache", {})["dir"] = str(self.out / "cache" / f"{run.condition}-s{run.seed}-{run.planner}")
        result = finetune(planner, train, fine, self.out / "stage2" / run.key)
        sets, timing = {}, {}
        with isolated_rng(derive_seed(row_seed, "eval")):
            for name, ev in self.evaluators().items():
                start = time.perf_counter()
                preds = ev.predict(result.planner)  # inference alone is timed (Table 2's overhead column)
                timing[name] = time.perf_counter() - start
                row = ev.score(run.key, preds)
                item = _row_json(row)
                if name == "held_out_maps":
                    item["predictions"] = {t: preds[t].poses.tolist() for t in self.figure_tokens() if t in preds}
                sets[name] = item
        out = {"run": run.__dict__, "fingerprint": fp, "sets": sets, "inference_s": timing,
               "stage2_final_loss": result.history[-1]["loss"] if result.history else None,
               "seconds": time.perf_counter() - t0}
        self.store.put(run.key, out)
        return out

    def figure_tokens(self) -> list[str]:
        from .figures import curved_scene_indices

        ev = self.evaluators()["held_out_maps"]
        chosen = curved_scene_indices(ev.dataset, ev.indices, int(self.cfg.eval.figures))
        return [ev.dataset.scene(i, load_image=False).token for i in chosen]

    # ------------------------------------------------------------------ the probe
    def probe_run(self, condition: str, seed: int) -> dict[str, Any]:
        key = f"probe-{condition}-s{seed}"
        fp = {"backbone": _plain(self.cfg.backbone), "pretrain": _plain(self.cfg.pretrain) if condition != "baseline" else None,
              "qa": _plain(self.cfg.qa), "data_seed": int(self.cfg.data_seed)}
        stored = self.store.get(key)
        if stored is not None and stored.get("fingerprint") == fp:
            return stored
        import torch

        from ..planner import images_to_tensor
        from ..qa.probe import probe

        backbone = self.load_backbone(self.condition_backbone(condition, seed)).eval()
        if not callable(getattr(backbone, "generate_answers", None)):
            raise ConfigError(f"backbone {self.cfg.backbone.name!r} cannot answer by generation "
                              f"(no generate_answers method): the probe needs it")
        scores: dict[str, Any] = {}
        with isolated_rng(derive_seed(seed, "probe", condition)), torch.no_grad():
            for kind in ("static", "dynamic"):
                ds = self.qa(f"probe_{kind}")
                answers: dict[str, str] = {}
                for start in range(0, len(ds), 16):
                    items = [ds[i] for i in range(start, min(len(ds), start + 16))]
                    images = images_to_tensor(np.stack([it["image"] for it in items]))
                    texts = backbone.generate_answers(images, [it["question"] for it in items],
                                                      int(self.cfg.qa.probe_max_new_tokens))
                    answers.update({it["id"]: a for it, a in zip(items, texts)})
                res = probe(ds.records, answers)
                scores[kind] = {"score": res.static if kind == "static" else res.dynamic,
                                "per_category": res.per_category,
                                "examples": [{"question": ds.records[i].question, "reference": ds.records[i].answer,
                                              "answer": answers.get(ds.records[i].id, "")} for i in range(min(3, len(ds)))]}
        out = {"condition": condition, "seed": seed, "fingerprint": fp, "scores": scores}
        self.store.put(key, out)
        return out


def _num(v: Any) -> float | None:
    """A finite float, or None (JSON has no NaN)."""
    return float(v) if v is not None and np.isfinite(float(v)) else None


def _row_json(row: Any) -> dict[str, Any]:
    s = row.summary
    return {"summary": {k: _num(s[k]) for k in ("nc", "dac", "ttc", "comfort", "ep", "score")},
            "n_valid": int(s["n_valid"]), "n_scenes": int(s["n_scenes"]),
            "l2": _num(row.l2.get("l2_avg")),
            "scores": {t: _num(v) for t, v in row.scene_scores.items()}}


@dataclass
class ReproduceResult:
    output_dir: Path
    tables: dict[str, Any]
    markdown: str
    wall_s: float
    figures: list[Path]


def resolve_tables(which: str) -> list[str]:
    if which == "all":
        return list(TABLES)
    if which not in TABLES:
        raise ConfigError(f"unknown table {which!r}; choose one of {', '.join(TABLES)} or all")
    return [which]


def reproduce(cfg: Any, which: str = "all", log: Callable[[str], None] = print) -> ReproduceResult:
    """Run (or resume) everything ``which`` needs, then write ``tables.md``, ``results.json`` and ``figures/``."""
    from tqdm.auto import tqdm

    from .figures import draw_differences
    from .report import build_table, markdown_table, probe_table
    from .store import write_json_atomic, write_text_atomic

    t0 = time.perf_counter()
    tables = resolve_tables(which)
    rep = Reproduction(cfg, log)
    rep.out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(rep.out / "protocol.yaml", _yaml(cfg))
    rep.data()
    reference = rep.reference_rows()
    runs = needed_runs(tables, cfg)
    seeds = [int(s) for s in cfg.seeds]
    probes = [(c, s) for c in cfg.tables.probe.backbones for s in seeds] if "probe" in tables else []
    done = sum(1 for r in runs if (rep.store.get(r.key) or {}).get("fingerprint") == rep.fingerprint(r))
    log(f"{len(runs)} stage-2 runs ({done} already finished) and {len(probes)} probe runs; output {rep.out}")
    results: dict[str, dict[str, Any]] = {}
    probe_runs: dict[str, list[dict[str, Any]]] = {}
    with tqdm(total=len(runs) + len(probes), desc="reproduce", unit="run", initial=0) as bar:
        plain = [r for r in runs if r.variant == "none"]
        for r in plain:
            bar.set_postfix_str(r.key)
            results[r.key] = rep.run(r)
            bar.update(1)
        for condition, seed in probes:  # before the Table 2 variants, which no other table needs
            bar.set_postfix_str(f"probe {condition} s{seed}")
            probe_runs.setdefault(condition, []).append(rep.probe_run(condition, seed))
            bar.update(1)
        for r in runs[len(plain):]:
            bar.set_postfix_str(r.key)
            results[r.key] = rep.run(r)
            bar.update(1)

    draws = int(cfg.eval.bootstrap_draws)
    out_tables: dict[str, Any] = {}
    md = [f"# geovla reproduce ({', '.join(tables)})", "",
          f"Protocol: {rep.out / 'protocol.yaml'}; seeds {seeds}; every row's stage 2 has identical settings.",
          "Differences: row minus its planner's baseline, mean over seeds and scenes, 95 % paired bootstrap "
          "interval resampling scenes and seeds (a scene a planner could not score counts 0).", ""]
    figures: list[Path] = []
    for table in tables:
        if table == "probe":
            data, text = probe_table(probe_runs)
            out_tables[table] = data
            md.append(text)
            continue
        groups = table_runs(table, cfg)
        by_row = {(p, c, v): [results[Run(p, c, v, s).key] for s in seeds] for p, rows in groups for c, v in rows}
        data = build_table(table, groups, by_row, list(SETS), draws)
        out_tables[table] = data
        md.append(markdown_table(table, data, SETS, reference))
        flat = [{**row, "set": s, "set_title": SETS[s]} for s, rows in data["sets"].items() for row in rows]
        fig = draw_differences(flat, rep.out / "figures" / f"{table}_differences.png", data["title"])
        if fig:
            figures.append(fig)
    if any(t in tables for t in ("table1", "table2", "table3")):
        figures += _qualitative(rep, cfg, tables, seeds[0])
    if "table1" in tables or "table3" in tables:
        md.append("Stage 1 (held-out Geo-QA retrieval / QA loss, first seed): " + "; ".join(
            f"{c}: {rep.stage1_report(c, seeds[0]).get('after')}" for c in ("static", "dynamic")
            if rep.stage1_report(c, seeds[0])) + "\n")
    wall = time.perf_counter() - t0
    md.append(f"Wall time of this invocation: {wall / 60:.1f} min (runs resumed from disk are not re-timed).\n")
    markdown = "\n".join(md)
    write_text_atomic(rep.out / "tables.md", markdown)
    write_json_atomic(rep.out / "results.json", {"tables": out_tables, "reference": {
        s: {m: {k: v for k, v in row.items() if k != "scores"} for m, row in refs.items()} for s, refs in reference.items()},
        "seeds": seeds, "wall_s": wall, "figures": [str(f) for f in figures]})
    return ReproduceResult(rep.out, out_tables, markdown, wall, figures)


def _qualitative(rep: Reproduction, cfg: Any, tables: Sequence[str], seed: int) -> list[Path]:
    from .figures import draw_qualitative

    ev = rep.evaluators()["held_out_maps"]
    tokens = rep.figure_tokens()
    paths = []
    planners = list(dict.fromkeys(p for t in tables if t != "probe" for p, _ in table_runs(t, cfg)))
    for planner in planners:
        methods = {}
        for condition, label in (("baseline", PLANNER_LABELS.get(planner, planner)),
                                 ("static", f"{PLANNER_LABELS.get(planner, planner)} + Geo-VLA")):
            got = rep.store.get(Run(planner, condition, "none", seed).key)
            if got:
                methods[label] = got["sets"]["held_out_maps"].get("predictions", {})
        p = draw_qualitative(ev.dataset, tokens, methods, rep.out / "figures" / f"qualitative_{planner}.png",
                             f"Turning and curved scenes on the held-out maps (seed {seed})")
        if p:
            paths.append(p)
    return paths


def _yaml(cfg: Any) -> str:
    from omegaconf import OmegaConf

    return OmegaConf.to_yaml(cfg)
