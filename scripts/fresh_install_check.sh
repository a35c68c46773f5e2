#!/usr/bin/env bash
# The newcomer's install, checked in a throwaway environment (about 9 minutes; not part of CI):
# torch pinned first (the CPU wheel), then `pip install geovla-plugin-dynvla` from this checkout (its geovla
# dependencies, geovla-core and geovla-adapter-hf, are not on the index, so their local paths are given too),
# then, from another folder: the core reads every map it bundles, and the planner builds with its default
# backbone and plans.
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
work="$(mktemp -d)"
python3 -m venv "$work/venv" && . "$work/venv/bin/activate"
python -m pip install --quiet --upgrade pip
python -m pip install --quiet "${GEOVLA_TORCH_SPEC:-torch==2.13.0}"
python -m pip install --quiet "$repo" "$repo/adapters/geovla-adapter-hf" "$repo/plugins/geovla-plugin-dynvla"
cd "$work"
python - <<'PY'
import geovla_core
from geovla_core.maps import load_map, sample_maps
from geovla_core.testing import planning_dataset

manager = geovla_core.get_plugin_manager()
assert not manager.failures, manager.failures
maps = [load_map(p) for p in sample_maps()]
print(f"bundled maps read by the core: {len(maps)} of {len(sample_maps())}")
planner = geovla_core.get_registry("planner").get("dynvla")()
print(f"dynvla on its default backbone {type(planner.backbone).__name__}: plan {planner.plan(planning_dataset(1)[0][0]).poses.shape}")
PY
echo "fresh install OK ($work)"
