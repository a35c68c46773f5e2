#!/usr/bin/env bash
# Installs geovla-core, every plugin under plugins/ and every adapter under adapters/ (editable) into
# the active Python environment. On this project's CPU machines torch 2.13.0 is pinned here (a wheel
# on local disk); pyproject ranges stay open (torch>=2.4). Set GEOVLA_TORCH_SPEC to choose another.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install --quiet --upgrade pip
python -m pip install --quiet "${GEOVLA_TORCH_SPEC:-torch==2.13.0}"
args=(-e ".[test,ray]")
# plugins whose tests need their test extra (an independent oracle): geovla-plugin-nuplan's GDAL writer (pyogrio)
with_test_extra=" plugins/geovla-plugin-nuplan/ "
for pkg in plugins/*/ adapters/*/; do
  if [ -f "$pkg/pyproject.toml" ]; then
    if [[ "$with_test_extra" == *" $pkg "* ]]; then args+=(-e "${pkg}[test]"); else args+=(-e "$pkg"); fi
  fi
done
python -m pip install --quiet "${args[@]}"
echo "installed: geovla-core and ${#args[@]} editable packages in total"
