#!/usr/bin/env bash
# Install into .venv and run the paper's experiment end to end (supervisor demo); outputs in demo-out/.
# With no HMAC key yet, the demo makes the default one (~/.config/modal-pid/key, 0600) for its unit and
# its push; supervisor push from another shell then signs with it (docs/security.md).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install.sh --venv .venv
exec .venv/bin/supervisor demo --out demo-out "$@"
