#!/usr/bin/env bash
# Install into .venv and run the paper's experiment end to end (supervisor demo); outputs in demo-out/.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install.sh --venv .venv
exec .venv/bin/supervisor demo --out demo-out "$@"
