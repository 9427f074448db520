#!/usr/bin/env bash
# endocp's LSTM against its PyTorch peer (bench/peers/torch_lstm.py) on the same data, in
# one run, and a table of training windows/s, held-out ADE and inference µs per prediction
# (docs/performance.md, "PyTorch peer").
#
#   bench/peers/compare_torch.sh [BUILD_DIR] [WORK_DIR]
#
# BUILD_DIR (default build) holds tools/endocp, bench/bench_lstm and
# bench/export_lstm_sequences; WORK_DIR (default a new temporary directory) receives the
# episode set, the export, both models and the logs, and an existing sim.h5 there is reused.
# Environment: EPISODES (1000 training + validation), TEST (200 held out), EPOCHS (12),
# THREADS (2), DTYPE (float32; torch's precision), TORCH_BLAS_DIR (a directory put first
# on LD_LIBRARY_PATH for torch only, e.g. OpenBLAS unpacked from libopenblas0-openmp:
# Debian's torch calls whatever libblas.so.3 the system selects, by default the reference
# BLAS, several times slower on these small matrices). The training settings are the
# protocol's LSTM (docs/protocol.md): 2 x 32, patience 4, lr 5e-3, decay 0.85, batch 16.
# Without torch (Debian: apt-get install python3-torch) it says so and exits 0.
set -euo pipefail

if [[ "${1:-}" == "-h" || "${1:-}" == "--help" ]]; then
  sed -n '2,17p' "$0" | sed 's/^# \{0,1\}//'
  exit 0
fi
build=$(cd "${1:-build}" && pwd)
work=${2:-$(mktemp -d -t compare_torch.XXXXXX)}
mkdir -p "$work"
here=$(cd "$(dirname "$0")" && pwd)
py=/usr/bin/python3
episodes=${EPISODES:-1000}
test_n=${TEST:-200}
epochs=${EPOCHS:-12}
threads=${THREADS:-2}
dtype=${DTYPE:-float32}
blas=${TORCH_BLAS_DIR:-}
if [[ -n "$blas" ]]; then
  py_env=(env "LD_LIBRARY_PATH=$blas${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}")
else
  py_env=(env)
fi

if ! "$py" -c "import torch" 2>/dev/null; then
  echo "compare_torch.sh: PyTorch is not installed for $py (Debian: apt-get install python3-torch); skipping"
  exit 0
fi
for tool in tools/endocp bench/bench_lstm bench/export_lstm_sequences; do
  if [[ ! -x "$build/$tool" ]]; then
    echo "compare_torch.sh: $build/$tool is missing; build first (cmake --build $build)" >&2
    exit 2
  fi
done

cd "$work"
echo "compare_torch.sh: working in $work"
if [[ ! -f sim.h5 ]]; then
  "$build/tools/endocp" simulate --episodes $((episodes + test_n)) --seed 7 --threads "$threads" \
    --out sim.h5 > simulate.log
fi
train_opts=(--layers 2 --hidden 32 --epochs "$epochs" --patience 4 --lr 5e-3 --lr-decay 0.85
            --batch 16 --seed 1)
ranges=(--episodes "0:$episodes" --test-episodes "$episodes:$((episodes + test_n))")

echo "== endocp train ($threads threads)"
"$build/tools/endocp" train --data sim.h5 "${ranges[@]}" "${train_opts[@]}" --threads "$threads" \
  --no-progress --out endocp_model.h5 | tee endocp_train.log

echo "== export and PyTorch peer ($threads threads, $dtype)"
"$build/bench/export_lstm_sequences" --data sim.h5 --episodes 0 "$episodes" \
  --test-episodes "$episodes" $((episodes + test_n)) "${train_opts[@]}" --out sequences.h5
"${py_env[@]}" "$py" "$here/torch_lstm.py" sequences.h5 --threads "$threads" --dtype "$dtype" \
  --evaluate endocp_model.h5 | tee torch_check.log

echo "== bench_lstm, Predict"
"$build/bench/bench_lstm" --benchmark_filter='BM_LstmPredict' --benchmark_min_time=0.5 \
  --benchmark_repetitions=3 --benchmark_report_aggregates_only=true | tee bench_lstm.log
# Shapes bench_lstm has (BM_LstmPredict/<hidden>/<layers>), for torch to time the same.
shapes=$(awk '/^BM_LstmPredict\/[0-9]+\/[0-9]+_median/ {
  split($1, a, "[/_]"); printf "%s%sx%s", (n++ ? "," : ""), a[4], a[3] }' bench_lstm.log)
"${py_env[@]}" "$py" "$here/torch_lstm.py" sequences.h5 --threads "$threads" --dtype "$dtype" \
  --predict-shapes "${shapes:-2x32}" | tee torch_train.log

# ---- the table
median() { sort -g | awk '{ v[NR] = $1 } END { print (NR % 2 ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2) }'; }
ours_rate=$(awk '/^epoch .* windows\/s/ { for (i = 1; i <= NF; ++i) if ($i == "windows/s") print $(i - 1) }' \
  endocp_train.log | median)
ours_ade=$(awk '/^Held-out/ { h = 1 } h && $1 == "lstm" { print $2; exit }' endocp_train.log)
torch_rate=$(awk '$1 == "RESULT" && $2 == "train_windows_per_s" { print $3 }' torch_train.log)
torch_ade=$(awk '$1 == "RESULT" && $2 == "heldout_ade_m" { print $3 }' torch_train.log)
check_ade=$(awk '/through the torch forward pass/ { for (i = 1; i <= NF; ++i) if ($i == "ADE") print $(i + 1) }' \
  torch_check.log)
ratio() { awk -v a="$1" -v b="$2" 'BEGIN { if (a > 0 && b > 0) printf "%.2f", a / b; else print "-" }'; }

echo
echo "| measure | endocp | PyTorch $(${py} -c 'import torch; print(torch.__version__)') ($dtype) | endocp speed-up |"
echo "| --- | --- | --- | --- |"
echo "| training, 2 x 32, $threads threads [windows/s, median epoch] | $ours_rate | $torch_rate | $(ratio "$ours_rate" "$torch_rate") |"
echo "| held-out ADE after training [m] | $ours_ade | $torch_ade | |"
for shape in ${shapes//,/ }; do
  layers=${shape%x*}
  hidden=${shape#*x}
  ours_us=$(awk -v n="BM_LstmPredict/$hidden/${layers}_median" '$1 == n {
    v = $4; if ($5 == "ns") v /= 1000; if ($5 == "ms") v *= 1000; print v }' bench_lstm.log)
  torch_us=$(awk -v s="${layers}x${hidden}" '$2 == "predict_us" && $3 == s { print $4 }' torch_train.log)
  echo "| one H = 10 prediction, 1 agent, $layers x $hidden [µs CPU] | $ours_us | $torch_us | $(ratio "$torch_us" "$ours_us") |"
done
echo
echo "Check: endocp's trained model through the torch forward pass gives held-out ADE" \
  "$check_ade m (endocp's own evaluation: $ours_ade m)."
