"""Atomic safetensors checkpoints of a stage-1 run: everything needed to continue exactly.

One file ``step-00000042.safetensors`` per checkpoint, holding
    ``param/<name>``          the trainable weights (LoRA and heads)
    ``optim/<i>/<key>``       AdamW's per-parameter tensors (i = position in the optimiser's groups)
    ``rng/<rank>/torch`` ...  every rank's torch (and CUDA) generator state
and, in the safetensors header, one JSON document with the step, data position, optimiser scalars
and groups, scheduler state, numpy/python RNG states and the config. Written to a temporary file in
the same directory and moved into place with ``os.replace``, so a kill never leaves a torn file.
"""

from __future__ import annotations

import json
import os
import random
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from ..errors import GeovlaError, GeovlaWarning

_NAME = re.compile(r"^step-(\d{8})\.safetensors$")


class CheckpointError(GeovlaError):
    """A checkpoint is missing, torn or does not match the run being resumed."""


def rng_state() -> dict[str, Any]:
    """This process's RNG states: torch tensors plus JSON-able numpy/python states."""
    np_state = np.random.get_state()
    return {
        "torch": torch.random.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "numpy": [np_state[0], np_state[1].tolist(), int(np_state[2]), int(np_state[3]), float(np_state[4])],
        "python": _jsonable(random.getstate()),
    }


def set_rng_state(state: dict[str, Any]) -> None:
    torch.random.set_rng_state(state["torch"])
    if state.get("cuda") and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    n = state["numpy"]
    np.random.set_state((n[0], np.asarray(n[1], dtype=np.uint32), n[2], n[3], n[4]))
    random.setstate(_tupled(state["python"]))


def _jsonable(x: Any) -> Any:
    return [_jsonable(v) for v in x] if isinstance(x, (tuple, list)) else x


def _tupled(x: Any) -> Any:
    return tuple(_tupled(v) for v in x) if isinstance(x, list) else x


@dataclass
class Checkpoint:
    step: int
    params: dict[str, torch.Tensor]
    optimizer: dict[str, Any]
    scheduler: dict[str, Any]
    rng: list[dict[str, Any]]  # one per rank
    meta: dict[str, Any]
    path: Path


def save_checkpoint(directory: str | Path, step: int, params: dict[str, torch.Tensor], optimizer: torch.optim.Optimizer,
                    scheduler: Any, rng_states: list[dict[str, Any]], meta: dict[str, Any], keep: int = 2) -> Path:
    """Write ``step-<step>.safetensors`` atomically and delete all but the newest ``keep`` checkpoints."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    tensors: dict[str, torch.Tensor] = {f"param/{k}": v.detach().cpu().contiguous() for k, v in params.items()}
    opt = optimizer.state_dict()
    scalars: dict[str, dict[str, Any]] = {}
    for idx, state in opt["state"].items():
        for key, value in state.items():
            if isinstance(value, torch.Tensor):
                tensors[f"optim/{idx}/{key}"] = value.detach().cpu().contiguous()
            else:
                scalars.setdefault(str(idx), {})[key] = value
    rng_json = []
    for rank, st in enumerate(rng_states):
        tensors[f"rng/{rank}/torch"] = st["torch"]
        for i, c in enumerate(st["cuda"]):
            tensors[f"rng/{rank}/cuda{i}"] = c
        rng_json.append({"numpy": st["numpy"], "python": st["python"], "cuda": len(st["cuda"])})
    header = {
        "step": step, "meta": meta, "optimizer_groups": opt["param_groups"], "optimizer_scalars": scalars,
        "optimizer_state_keys": sorted(str(k) for k in opt["state"]), "scheduler": scheduler.state_dict(),
        "rng": rng_json, "format_version": 1,
    }
    final = out / f"step-{step:08d}.safetensors"
    tmp = out / f".{final.name}.{os.getpid()}.tmp"
    save_file(tensors, str(tmp), metadata={"geovla": json.dumps(header)})
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, final)
    for old in list_checkpoints(out)[:-keep] if keep > 0 else []:
        old.unlink(missing_ok=True)
    return final


def list_checkpoints(directory: str | Path) -> list[Path]:
    """Complete checkpoints in ``directory``, oldest first (temporary files are ignored)."""
    d = Path(directory)
    if not d.is_dir():
        return []
    return sorted((p for p in d.iterdir() if _NAME.match(p.name)), key=lambda p: p.name)


def load_checkpoint(path: str | Path) -> Checkpoint:
    path = Path(path)
    try:
        with safe_open(str(path), framework="pt") as fh:
            header = json.loads(fh.metadata()["geovla"])
            tensors = {k: fh.get_tensor(k) for k in fh.keys()}
    except (OSError, KeyError, json.JSONDecodeError, Exception) as exc:  # safetensors raises its own types
        raise CheckpointError(f"{path}: not a readable geovla checkpoint ({type(exc).__name__}: {exc})") from None
    try:
        params = {k[len("param/"):]: v for k, v in tensors.items() if k.startswith("param/")}
        state: dict[int, dict[str, Any]] = {int(k): {} for k in header["optimizer_state_keys"]}
        for k, v in tensors.items():
            if k.startswith("optim/"):
                _, idx, key = k.split("/", 2)
                state[int(idx)][key] = v
        for idx, extra in header["optimizer_scalars"].items():
            state[int(idx)].update(extra)
        rng = []
        for rank, st in enumerate(header["rng"]):
            rng.append({"torch": tensors[f"rng/{rank}/torch"], "numpy": st["numpy"], "python": st["python"],
                        "cuda": [tensors[f"rng/{rank}/cuda{i}"] for i in range(st["cuda"])]})
        optimizer = {"state": state, "param_groups": header["optimizer_groups"]}
        step, scheduler, meta = int(header["step"]), header["scheduler"], dict(header.get("meta") or {})
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise CheckpointError(f"{path}: not a readable geovla checkpoint (its header is incomplete: missing or "
                              f"malformed {exc})") from None
    return Checkpoint(step, params, optimizer, scheduler, rng, meta, path)


def latest_checkpoint(directory: str | Path) -> Checkpoint | None:
    """The newest readable checkpoint. A torn or unreadable newest one (a disk that filled up, a copy cut
    short) falls back to the previous kept checkpoint with a warning naming both; if none is readable the
    error names the newest and says how many others were tried."""
    found = list_checkpoints(directory)
    if not found:
        return None
    newest_error: CheckpointError | None = None
    for path in reversed(found):
        try:
            ck = load_checkpoint(path)
        except CheckpointError as exc:
            newest_error = newest_error or exc
            continue
        if newest_error is not None:
            warnings.warn(f"{newest_error}; resuming from the previous kept checkpoint {path.name} (step {ck.step}) "
                          f"instead (delete the unreadable file to silence this)", GeovlaWarning, stacklevel=2)
        return ck
    assert newest_error is not None
    more = f" (and the {len(found) - 1} older one(s) are unreadable too)" if len(found) > 1 else ""
    raise CheckpointError(f"{newest_error}{more}; start without resume or in another output folder")


# Settings that never change what is trained, so a resumed run may change them.
RESUME_FREE_KEYS = frozenset({"log_every", "eval_every", "checkpoint_every", "keep_checkpoints", "save_adapter",
                              "save_merged", "tensorboard", "progress", "data.num_workers", "distributed.backend"})


def changed_keys(old: dict[str, Any], new: dict[str, Any], free: frozenset[str] = RESUME_FREE_KEYS) -> list[str]:
    """Dotted keys whose value differs between two (nested) configs, logistics keys excepted."""
    def flat(d: Any, prefix: str = "") -> dict[str, Any]:
        if isinstance(d, dict) and d:
            out: dict[str, Any] = {}
            for k, v in d.items():
                out.update(flat(v, f"{prefix}{k}."))
            return out
        return {prefix[:-1]: d}
    a, b = flat(json.loads(json.dumps(old, default=str))), flat(json.loads(json.dumps(new, default=str)))
    return sorted(k for k in set(a) | set(b) if k not in free and a.get(k) != b.get(k))


def restore_decoder_run(ck: Any, run_key: dict[str, Any], decoder: torch.nn.Module, optimizer: Any, scheduler: Any,
                        rng: np.random.Generator, *, run_name: str, rank: int = 0) -> tuple[int, list[int]]:
    """Load a decoder-only run's checkpoint (stage 2, RL) into the decoder, optimiser, scheduler and RNGs.

    Refuses a checkpoint of another run (``run_key`` differs, named) or of another decoder (a weight missing or
    of another shape). Returns (step, the remaining batch order)."""
    meta = ck.meta
    wrong = [k for k, v in run_key.items() if meta.get(k) != v]
    if wrong:
        raise CheckpointError(f"{ck.path}: was written by a different {run_name} run ({', '.join(wrong)} differ); "
                              f"use another output_dir or start without resume")
    own = dict(decoder.named_parameters())
    missing = sorted(set(own) - set(ck.params))
    if missing:
        raise CheckpointError(f"{ck.path}: lacks decoder weight(s) {', '.join(missing[:3])}")
    with torch.no_grad():
        for k, p in own.items():
            if tuple(ck.params[k].shape) != tuple(p.shape):
                raise CheckpointError(f"{ck.path}: weight {k} has shape {tuple(ck.params[k].shape)}, "
                                      f"the decoder's is {tuple(p.shape)}")
            p.copy_(ck.params[k].to(p.device, p.dtype))
    optimizer.load_state_dict(ck.optimizer)
    scheduler.load_state_dict(ck.scheduler)
    set_rng_state(ck.rng[min(rank, len(ck.rng) - 1)])
    rng.bit_generator.state = meta["numpy_generator"]
    return int(ck.step), [int(i) for i in meta["order"]]
