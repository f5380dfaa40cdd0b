#!/usr/bin/env bash
# The main job: with no arguments, simulate the paper's forward swim (f = 1 Hz, P3 = 15 deg) and
# write out/forward.csv and out/forward.png.  With arguments: any robofish command.
set -euo pipefail
cd "$(dirname "$0")"
scripts/bootstrap.sh
if [ $# -eq 0 ]; then
  mkdir -p out
  set -- simulate robofish --cmd f=1.0 P3=15 --duration 30 --out out/forward.csv --plot out/forward.png
fi
exec .venv/bin/robofish "$@"
