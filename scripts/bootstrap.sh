#!/usr/bin/env bash
# Creates .venv on first use and (re)installs robofish with all extras whenever pyproject.toml changes.
set -euo pipefail
cd "$(dirname "$0")/.."
stamp=".venv/.installed-$(sha256sum pyproject.toml | cut -c1-16)"
if [ ! -f "$stamp" ]; then
  [ -x .venv/bin/python ] || python3 -m venv .venv
  echo "robofish: installing into .venv (first use takes a minute or two)..." >&2
  .venv/bin/python -m pip install -q --upgrade pip >&2
  .venv/bin/python -m pip install -q -e ".[all]" >&2
  rm -f .venv/.installed-*
  touch "$stamp"
fi
