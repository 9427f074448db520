#!/usr/bin/env bash
# The metadata corruption sweep as a test (tests/corruption/corruption_sweep.cpp): a small
# simulate file and a model file, every STRIDE-th metadata byte flipped in turn, each
# damaged copy through `endocp verify` and a reader. Fails on any silent change (a reader
# or verify accepting a file whose content or result changed), any crash and any hang.
#
#   sweep_test.sh ENDOCP SWEEP WORKDIR KIND STRIDE     (KIND: set | model)
set -euo pipefail
endocp=$1 sweep=$2 work=$3 kind=$4 stride=$5
rm -rf "$work" && mkdir -p "$work" && cd "$work"
"$endocp" simulate --episodes 4 --seed 3 --threads 1 --quiet --out set.h5
file=set.h5
if [ "$kind" = model ]; then
  "$endocp" train --data set.h5 --epochs 1 --hidden 16 --layers 1 --threads 1 --quiet --out model.h5
  file=model.h5
fi
status=0
"$sweep" "$file" "$kind" --stride "$stride" --list > sweep.txt || status=$?
cat sweep.txt
if [ "$status" -ne 0 ]; then echo "sweep_test: a silent change (exit $status)"; exit 1; fi
if grep -qE 'crash [1-9]|hang [1-9]' sweep.txt; then echo "sweep_test: a crash or a hang"; exit 1; fi
echo "sweep_test: no silent change, no crash, no hang"
