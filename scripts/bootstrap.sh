#!/usr/bin/env bash
# Creates .venv on first use and (re)installs robofish with all extras whenever pyproject.toml changes.
set -euo pipefail
cd "$(dirname "$0")/.."
stamp=".venv/.installed-$(sha256sum pyproject.toml | cut -c1-16)"
if [ ! -f "$stamp" ]; then
  [ -x .venv/bin/python ] || python3 -m venv .venv
  echo "robofish: installing into .venv (first use takes a minute or two; log: .venv/install.log)..." >&2
  if ! { .venv/bin/python -m pip install --upgrade pip && .venv/bin/python -m pip install -e ".[all]"; } \
       > .venv/install.log 2>&1; then
    tail -30 .venv/install.log >&2
    echo "robofish: installation failed (full log: .venv/install.log)" >&2
    exit 1
  fi
  rm -f .venv/.installed-*
  touch "$stamp"
fi
