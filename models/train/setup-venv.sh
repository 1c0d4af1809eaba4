#!/usr/bin/env bash
# Create (once) and reuse the training venv outside the repository.
# Usage: models/train/setup-venv.sh [VENV]   (default /root/.cache/sutureformer/venv)
# EXTRAS (default `test`) names the optional dependency groups; train-all.sh adds `plots`.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venv="${1:-${SUTUREFORMER_VENV:-$HOME/.cache/sutureformer/venv}}"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet --upgrade pip
fi
# pip skips what is already installed at the pinned versions.
"$venv/bin/pip" install --quiet -e "$here[${EXTRAS:-test}]"
echo "$venv"
