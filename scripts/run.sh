#!/usr/bin/env bash
# Set up (if needed) and run the main job: one allocation cycle of the paper's scenario with the
# default policy of rmfs run (the shipped improved_dqn), KPIs printed and written to out/summary.json.
# Extra arguments go to 'rmfs run'.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
RMFS_SKIP_BROWSER=1 bash scripts/setup.sh
mkdir -p out
exec .venv/bin/rmfs run --json out/summary.json "$@"
