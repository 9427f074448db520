#!/usr/bin/env bash
# ctest ExportLstmSequences.MatchesTheEpisodeSet: simulate a few episodes, export them and
# check the export against references computed from the states (check_export.py).
#   test_export.sh ENDOCP EXPORT_TOOL WORK_DIR     (exit 77 = skipped: no h5py)
set -euo pipefail
endocp=$1 export_tool=$2 work=$3
here=$(cd "$(dirname "$0")" && pwd)
if ! /usr/bin/python3 -c "import h5py, numpy" 2>/dev/null; then
  echo "test_export.sh: /usr/bin/python3 has no h5py/numpy; skipped"
  exit 77
fi
rm -rf "$work" && mkdir -p "$work" && cd "$work"
"$endocp" simulate --episodes 14 --seed 3 --threads 1 --no-progress --out sim.h5 > /dev/null
"$export_tool" --data sim.h5 --episodes 0 10 --test-episodes 10 14 --hidden 4 --layers 1 \
  --val-fraction 0.2 --seed 5 --out seq.h5
/usr/bin/python3 "$here/check_export.py" sim.h5 seq.h5 0 10 10 14 0.2
