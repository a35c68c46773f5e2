"""``geovla plan --planner DIR (--scene DATASET [--index I ...] | --input INPUT.json)``: trajectories as JSON.

Output: one NAVSIM-style object per input, ``{"token", "trajectory": {"poses": [[x, y, heading], ...],
"interval_length": 0.5}}`` (a list when several inputs are planned), to stdout or ``--output``. An
``--output`` ending in ``.jsonl`` is a predictions file that ``geovla evaluate --predictions`` reads
(``docs/predictions-format.md``: one ``{"token", "poses", "interval_length"}`` a line, full precision).
``INPUT.json``: ``{"image": "front.png", "history": [[x, y, h] x 4], "ego_state": {"velocity": [vx, vy],
"acceleration": [ax, ay]}, "command": "left" | "straight" | "right" | "unknown"}`` (image path relative to the file),
and for a planner reading earlier front frames (DynVLA's ``past_frame``) ``"past_images": [{"image": "front_1s.png",
"time_s": -1.0}]``; from ``--scene`` those frames are rendered from the scenes' past agents.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from ..types import InvalidPlan


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("plan", help="plan trajectories with a saved planner (NAVSIM JSON)")
    p.add_argument("--planner", required=True, help="a directory saved by planner.save_pretrained / geovla finetune")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--scene", help="a scene dataset directory (geovla scenes build)")
    src.add_argument("--input", help="a JSON planning input (see geovla plan --help)")
    p.add_argument("--index", type=int, action="append", help="scene index (repeatable; default 0)")
    p.add_argument("--all", action="store_true", help="plan every scene of the dataset (split)")
    p.add_argument("--split", default=None, help="only scenes of this split (train / holdout)")
    p.add_argument("--output", "-o", help="write the JSON here instead of stdout")
    p.set_defaults(func=run)


def load_planner(directory: str):
    """A saved planner, through the registry entry named in its ``geovla_planner.json``."""
    from pathlib import Path

    from ..errors import ConfigError
    from ..plugins import get_registry

    marker = Path(directory) / "geovla_planner.json"
    if not marker.is_file():
        raise ConfigError(f"{directory}: not a saved planner (no geovla_planner.json)")
    try:
        name = json.loads(marker.read_text()).get("planner")
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{marker}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
    if not isinstance(name, str):
        raise ConfigError(f"{marker}: field 'planner' (the registered planner name) is missing")
    return get_registry("planner").get(name)({"pretrained": str(directory)})


def read_input(path: str):
    from pathlib import Path

    import numpy as np
    from PIL import Image

    from ..errors import ValidationError
    from ..types import EgoState, PlanningInput

    file = Path(path)
    try:
        rec = json.loads(file.read_text())
    except FileNotFoundError:
        raise ValidationError(f"{file}: input file not found") from None
    except json.JSONDecodeError as exc:
        raise ValidationError(f"{file}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
    for key in ("image", "history", "ego_state", "command"):
        if key not in rec:
            raise ValidationError(f"{file}: field '{key}' is missing")
    image_path = file.parent / rec["image"]
    try:
        image = np.asarray(Image.open(image_path).convert("RGB"))
    except (OSError, ValueError) as exc:
        raise ValidationError(f"{file}: field 'image': cannot read {image_path} ({exc})") from None
    past = rec.get("past_images") or []
    if not isinstance(past, list) or any(not isinstance(p, dict) or "image" not in p or "time_s" not in p
                                         for p in past):
        raise ValidationError(f"{file}: field 'past_images' must be a list of {{\"image\": path, \"time_s\": -1.0}}")
    past_images = []
    for k, p in enumerate(past):
        try:
            past_images.append(np.asarray(Image.open(file.parent / str(p["image"])).convert("RGB")))
        except (OSError, ValueError) as exc:
            raise ValidationError(f"{file}: field 'past_images[{k}].image': cannot read {p['image']} ({exc})") from None
    ego = rec["ego_state"] or {}
    try:
        state = EgoState(tuple(ego.get("velocity", (0, 0))), tuple(ego.get("acceleration", (0, 0))))
        return PlanningInput(image, np.asarray(rec["history"], dtype=np.float64), state, rec["command"],
                             token=rec.get("token"), past_images=tuple(past_images),
                             past_times_s=tuple(p["time_s"] for p in past))
    except ValidationError as exc:
        raise ValidationError(f"{file}: {exc}") from None


def run(args: argparse.Namespace) -> int:
    planner = load_planner(args.planner)
    if args.input:
        inputs = [read_input(args.input)]
    else:
        from ..scenes.dataset import SceneDataset

        from ..recipe.plan_samples import planner_dataset

        scenes = planner_dataset(SceneDataset(args.scene, split=args.split), planner)  # earlier frames if it reads them
        indices = range(len(scenes)) if args.all else (args.index or [0])
        inputs = []
        for i in indices:
            try:
                inputs.append(scenes[i].input)
            except IndexError as exc:
                from ..errors import ValidationError

                raise ValidationError(str(exc)) from None
    trajectories = [(x.token, planner.plan(x)) for x in inputs]
    if args.output and str(args.output).endswith(".jsonl"):
        from ..atomic import atomic_write_text

        atomic_write_text(args.output, "".join(json.dumps({"token": t, **_entry(tr)}) + "\n" for t, tr in trajectories))
        print(f"{args.output}: {len(trajectories)} trajectories")
        return 0
    results = [{"token": t, "trajectory": tr.to_dict()} for t, tr in trajectories]
    text = json.dumps(results[0] if len(results) == 1 else results, indent=2)
    if args.output:
        from ..atomic import atomic_write_text, check_output_file

        atomic_write_text(check_output_file(args.output, what="output file"), text + "\n")
    else:
        print(text)
    return 0


def _entry(plan: Any) -> dict[str, Any]:
    """A predictions-file entry at full precision; an invalid plan keeps its reason (scored invalid)."""
    if isinstance(plan, InvalidPlan):
        return plan.to_dict()
    return {"poses": plan.poses.tolist(), "interval_length": plan.interval_s}
