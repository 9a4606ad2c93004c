#!/usr/bin/env bash
# One-stop set-up: creates .venv at the repository root (or reuses it) and installs rmfs-agents with
# everything the main job and the tests need. Safe to run again; it only does what is missing.
#   scripts/setup.sh          core + the extras viz, dev, learn (torch), rl, distributed (ray), notebook
#                             (jupyterlab: about 40 small packages, 110 MB, some 15 s from the wheel cache)
# torch is an extra (pyproject.toml): it is installed first, the pinned CPU wheel, so that no extra that
# needs torch (learn, rl) makes pip pull a CUDA build.
#   RMFS_SKIP_BROWSER=1 ...   do not install Debian chromium (browser test then fails, it never skips)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
py="${PYTHON:-python3.11}"
command -v "$py" >/dev/null 2>&1 || py=python3
stamp=".venv/.rmfs-setup-$(sha1sum pyproject.toml scripts/setup.sh | sha1sum | cut -c1-12)"
if [ ! -x .venv/bin/python ]; then
  "$py" -m venv .venv
fi
if [ ! -f "$stamp" ]; then
  pipopts=(-q --disable-pip-version-check)
  [ -d /opt/wheels ] && pipopts+=(--find-links /opt/wheels)
  # The CPU build of torch: pinned so that pip never pulls a multi-GB CUDA build. From /opt/wheels where
  # it lies there, else from the CPU index (PyPI's Linux torch is the CUDA one).
  torchopts=()
  compgen -G "/opt/wheels/torch-2.13.0*.whl" >/dev/null \
    || torchopts=(--extra-index-url https://download.pytorch.org/whl/cpu)
  .venv/bin/python -m pip install "${pipopts[@]}" "${torchopts[@]}" "torch==2.13.0"
  .venv/bin/python -m pip install "${pipopts[@]}" "torch==2.13.0" -e ".[viz,dev,learn,rl,distributed,notebook]"
  rm -f .venv/.rmfs-setup-*
  touch "$stamp"
fi
# The motion layer's compiled core (rmfs_agents/warehouse/pibt.c), built once per version of its source;
# without a C compiler the pure-Python planner runs (the same moves, slower).
.venv/bin/python -m rmfs_agents.warehouse.traffic_native || echo "setup: no compiled PIBT core" >&2
# Solara's JavaScript comes from a CDN, which is unreachable offline: fill its cache from npm.
.venv/bin/python scripts/fill_solara_cdn.py
if [ "${RMFS_SKIP_BROWSER:-0}" != 1 ] && ! command -v chromium >/dev/null 2>&1; then
  if command -v apt-get >/dev/null 2>&1; then
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
      || echo "setup: could not install Debian chromium; the browser test will fail" >&2
  fi
fi
