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
# Byte-compile the package's sources whenever one changed: an editable install writes no .pyc, and with
# PYTHONDONTWRITEBYTECODE set Python would compile every module again at every start (a third of a
# warm `robofish simulate`'s CPU).  Python still reads .pyc files, and ignores one older than its source.
pyc_stamp=".venv/.pyc-stamp"
src_dirs=(robofish blocks fmu_export sims web_viewer assemblies)
if [ ! -f "$pyc_stamp" ] || [ -n "$(find "${src_dirs[@]}" -name '*.py' -newer "$pyc_stamp" -print -quit)" ]; then
  touch "$pyc_stamp.new"   # before compiling: a file edited meanwhile is compiled at the next start
  .venv/bin/python -m compileall -q "${src_dirs[@]}" > /dev/null 2>&1 || true
  mv -f "$pyc_stamp.new" "$pyc_stamp"
fi
