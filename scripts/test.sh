#!/usr/bin/env bash
# Set up (if needed) and run the whole test suite: lint, then pytest (browser and notebook tests included).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/setup.sh
.venv/bin/ruff check .
exec .venv/bin/python -m pytest -q "$@"
