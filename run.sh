#!/usr/bin/env bash
# The main job: with no arguments, simulate the paper's forward swim (f = 1 Hz, P3 = 15 deg) and
# write out/forward.csv and out/forward.png (in the clone).  With arguments: any robofish command,
# run from the caller's folder (relative assembly paths and outputs are the caller's).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
(cd "$here" && scripts/bootstrap.sh)
if [ $# -eq 0 ]; then
  mkdir -p "$here/out"
  set -- simulate robofish --cmd f=1.0 P3=15 --duration 30 --out "$here/out/forward.csv" --plot "$here/out/forward.png"
fi
exec "$here/.venv/bin/robofish" "$@"
