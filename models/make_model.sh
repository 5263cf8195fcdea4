#!/usr/bin/env bash
# Reproduces the shipped model (models/pretrained/) and prints its evaluation on people P1 and P2,
# who are never seen in training, beside the supervised fingerprinting baseline.
#
#   make model            (or: bash models/make_model.sh)
#
# Steps: simulate office recordings (P0 for training, P1 and P2 for testing; the simulator's
# foot-PDR velocity is the training signal; one minute of the empty room, whose background the
# chart subtracts), train PCC (lite, window 10 s, complex_residual) and the fp baseline
# on P0, evaluate both on P1 and P2 through ONNX, copy the PCC model to models/pretrained/.
# 20-45 minutes on two CPU cores (PCC 13 min alone, 36 min beside another training; fp 4-7 min; the rest simulation and evaluation).
# Environment overrides: WORK (scratch folder, default build/model), TRAIN_MINUTES (P0 length),
# TEST_MINUTES, EPOCHS, FP_EPOCHS, MAX_MINUTES, THREADS, LR, SHIP, PCC, SCENARIO (the simulated room of every
# recording: office, or office-lively for issue 33's lively end), RECIPE (the PCC model's robustness
# options, models/README.md "Robustness"; the fp baseline keeps the plain preprocessing). Recordings are reused when a file of the same
# person, length and seed exists in WORK: delete WORK after a change to the simulator.
set -euo pipefail
cd "$(dirname "$0")/.."

PCC=${PCC:-.venv/bin/pcc}
WORK=${WORK:-build/model}
TRAIN_MINUTES=${TRAIN_MINUTES:-32}
TEST_MINUTES=${TEST_MINUTES:-5}
EPOCHS=${EPOCHS:-12}
FP_EPOCHS=${FP_EPOCHS:-6}
MAX_MINUTES=${MAX_MINUTES:-45}
THREADS=${THREADS:-1}
LR=${LR:-1e-3}
RECIPE=${RECIPE:---batch-size 32 --normalise complex_residual --empty-room $WORK/none.h5}
SHIP=${SHIP:-1}  # 0: leave models/pretrained alone (other recipes, e.g. TRAIN_MINUTES=20)
SCENARIO=${SCENARIO:-office}
mkdir -p "$WORK"

simulate() {  # person seed minutes -> $WORK/<person>.h5 (a link to the file named by all three)
    local out="$WORK/$1-$3min-seed$2.h5"
    if [[ ! -s "$out" ]]; then
        echo "== simulate $1 ($3 min, seed $2) -> $out" >&2
        "$PCC" simulate --out "$out" --person "$1" --minutes "$3" --seed "$2" --scenario "$SCENARIO" --quiet
    fi
    ln -sf "$(basename "$out")" "$WORK/$1.h5"
}
simulate P0 0 "$TRAIN_MINUTES"
simulate P1 1 "$TEST_MINUTES"
simulate P2 2 "$TEST_MINUTES"
simulate none 100 1  # the training room with nobody in it (session 0, as P0)

for method in pcc fp; do
    echo "== train $method on P0 -> $WORK/$method" >&2
    options=()
    epochs=$FP_EPOCHS
    [[ $method == pcc ]] && read -r -a options <<< "$RECIPE" && epochs=$EPOCHS
    OMP_NUM_THREADS=$THREADS nice "$PCC" train --data "$WORK/P0.h5" --out "$WORK/$method" --method "$method" \
        --arch lite --window-s 10 --epochs "$epochs" --lr "$LR" --max-minutes "$MAX_MINUTES" --threads "$THREADS" --seed 0 \
        "${options[@]}" | tail -n 1 | tee "$WORK/$method.train.json"
done

pcc_model="$WORK/pcc"
if [[ $SHIP == 1 ]]; then
    mkdir -p models/pretrained
    cp "$WORK/pcc/model.onnx" "$WORK/pcc/model.json" models/pretrained/
    pcc_model=models/pretrained
fi

echo "== evaluate (ONNX, as the gateway serves it)" >&2
for method in pcc fp; do
    for person in P1 P2; do
        model="$WORK/$method"
        [[ $method == pcc ]] && model=$pcc_model
        "$PCC" evaluate --model "$model" --data "$WORK/$person.h5" --plot "$WORK/$method-$person.png" \
            | tail -n 1 | tee "$WORK/$method-$person.eval.json"
    done
done
