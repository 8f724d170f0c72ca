#!/usr/bin/env bash
# The protocol-v2 training pipeline on one GPU (docs/training.md): the opponent model on v2
# datasets, then every helping-policy variant x SEEDS training seeds, as parallel processes.
#
#     bash models/train_v2.sh all                  # everything, in order
#     bash models/train_v2.sh opponent             # v2 datasets + opponent model -> models/checkpoints/opponent_v2.msgpack
#     bash models/train_v2.sh end2end              # End2end lambda_e 0 / 1 x SEEDS (no opponent model)
#     bash models/train_v2.sh basemodel            # basemodel, its ablations, ours, PL lambda_e 0 x SEEDS
#
# Runs go to $OUT/seed<S>/<name>/ (policy_<name>.msgpack, curve.csv/png, config.json) and logs to
# $OUT/logs/. Each run has the configured number of updates times UPDATES_SCALE, capped at MINUTES
# of training wall-clock (a run cut by the cap says so in its checkpoint's metadata). The committed
# checkpoints came from seed 0 (models/checkpoints/policy_<name>.msgpack); seeds 1 and 2 measure the
# training-seed spread (docs/results.md).
set -u
STAGE=${1:-all}
OUT=${OUT:-results/v2}
SEEDS=${SEEDS:-"0 1 2"}
MINUTES=${MINUTES:-4}        # cap per run (phase-1 runs, End2end)
MINUTES2=${MINUTES2:-$MINUTES}  # cap of the phase-2 runs (ours, PL lambda_e 0), after basemodel
UPDATES_SCALE=${UPDATES_SCALE:-1}
FRACTION=${FRACTION:-0.06}  # GPU memory per policy process (up to 15 at once)
OPP_CONFIG=${OPP_CONFIG:-models/configs/opponent_v2.json}
CLI() { python -c "from benchmark.app.cli import app; app()" "$@"; }
T() {  # T SEED VARIANT [MINUTES]: one policy run
  XLA_PYTHON_CLIENT_MEM_FRACTION=$FRACTION CLI train policy --no-progress --seed "$1" \
    --out "$OUT/seed$1" --config "models/configs/policy/$2.json" --max-minutes "${3:-$MINUTES}" \
    --updates-scale "$UPDATES_SCALE" > "$OUT/logs/$2_seed$1.log" 2>&1
}
mkdir -p "$OUT/logs"
t0=$(date +%s)

opponent() {
  XLA_PYTHON_CLIENT_MEM_FRACTION=${OPP_FRACTION:-0.75} CLI train opponent --config "$OPP_CONFIG" --out "$OUT/opponent" \
    --install models/checkpoints/opponent_v2.msgpack > "$OUT/logs/opponent.log" 2>&1 || return 1
  cp "$OUT/opponent/train_summary.json" "$OUT/opponent/metrics.jsonl" "$OUT/" 2>/dev/null
  CLI eval opponent --checkpoint models/checkpoints/opponent_v2.msgpack --out "$OUT/opponent_eval" \
    --no-predictors >> "$OUT/logs/opponent.log" 2>&1
}

end2end() {
  for s in $SEEDS; do
    for v in end2end_lambda0 end2end_lambda1; do T "$s" "$v" & done
  done
  wait
}

basemodel() {
  for s in $SEEDS; do
    T "$s" basemodel_wo_capability &
    T "$s" basemodel_lambda1 &
    # basemodel (phase 1), then the two phase-2 runs that start from it
    ( T "$s" basemodel && { T "$s" ours "$MINUTES2" & T "$s" basemodel_pl_lambda0 "$MINUTES2" & wait; } ) &
  done
  wait
}

case "$STAGE" in
  opponent) opponent ;;
  end2end) end2end ;;
  basemodel) basemodel ;;
  policies) end2end & basemodel & wait ;;
  all) opponent && { end2end & basemodel & wait; } ;;
  *) echo "usage: $0 all|opponent|end2end|basemodel|policies" >&2; exit 2 ;;
esac
echo "$STAGE: $(( $(date +%s) - t0 )) s wall" | tee -a "$OUT/timing.txt"
