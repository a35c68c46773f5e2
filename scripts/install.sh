#!/usr/bin/env bash
# Installs geovla-core, every plugin under plugins/ and every adapter under adapters/ (editable) into
# the active Python environment. On this project's CPU machines torch 2.13.0 is pinned here (a wheel
# on local disk); pyproject ranges stay open (torch>=2.4). Set GEOVLA_TORCH_SPEC to choose another.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install --quiet --upgrade pip
python -m pip install --quiet "${GEOVLA_TORCH_SPEC:-torch==2.13.0}"
args=(-e ".[test,ray]")
# every package with a [test] extra gets it (independent oracles such as pyxodr, pyogrio's GDAL writer),
# so the README's test command skips no test that an install would enable
for pkg in plugins/*/ adapters/*/; do
  [ -f "$pkg/pyproject.toml" ] || continue
  if grep -qE '^test[[:space:]]*=' "$pkg/pyproject.toml"; then args+=(-e "${pkg}[test]"); else args+=(-e "$pkg"); fi
done
python -m pip install --quiet "${args[@]}"
echo "installed: geovla-core and ${#args[@]} editable packages in total"
