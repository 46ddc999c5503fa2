#!/usr/bin/env bash
# The VIPE paper's tables on BVPE-synth, regenerated into docs/results.md:
# input visible / IR / fused (Table 5), the no-fusion / no-ECA / no-MSF
# ablation on the normal and dark-scene sets (Table 6), M in {5, 7, 9, 11}
# (Table 7) and the four perturbations, visible-only against fused
# (Table 9), each in float and int8.
#
# Every variant is trained from scratch on the same budget, so that the rows
# of a table compare like with like; the budget is set below and recorded
# in the report. It is far smaller than the shipped weights' (see
# weights/blobs/vipe-pose.json), so compare rows with each other, not with
# the shipped figures.
#
#   WORK          scratch folder (default /tmp/orbpose-results); the
#                 rendered sets are shared with scripts/train-vipe.sh's
#                 folder when TRAIN_WORK points at it
#   TRAIN_WORK    folder of scripts/train-vipe.sh (default /tmp/orbpose-train)
#   EPOCHS        pose epochs a variant trains (default 2)
#   PAIRS         training pairs a variant trains on (default 1024)
#   FUSION_EPOCHS fusion epochs of the no-ECA fusion net (default 3, as shipped)
#   FUSION_PAIRS  its training pairs (default 384, as shipped)
#   EVAL_PAIRS    pairs of each evaluation set (default: all of it, 730;
#                 600 for the dark scene)
#   RENDER_COUNT  pairs to render per set (default: the split's full size)
#   LR            pose learning rate (default 5e-4, as shipped)
#   VARIANTS      the variants to run, e.g. "full visible infrared"
#                 (default: all eight; the others' cells stay empty)
#   ORBPOSE       an orbpose binary to run (default: build the release one)
#   POSITION_WEIGHT  weight of the position terms of the pose loss
#                 (default 100, as shipped; the paper's loss is 1)
#
# Resumable: trained checkpoints, blobs and reports already in WORK are kept.
set -euo pipefail
cd "$(dirname "$0")/.."

work=${WORK:-/tmp/orbpose-results}
train_work=${TRAIN_WORK:-/tmp/orbpose-train}
epochs=${EPOCHS:-2}
pairs=${PAIRS:-1024}
fusion_epochs=${FUSION_EPOCHS:-3}
fusion_pairs=${FUSION_PAIRS:-384}
eval_pairs=${EVAL_PAIRS:-730}
count_args=()
[ -n "${RENDER_COUNT:-}" ] && count_args=(--count "$RENDER_COUNT")
lr=${LR:-5e-4}
position_weight=${POSITION_WEIGHT:-100}
if [ -n "${ORBPOSE:-}" ]; then
    orbpose=("$ORBPOSE")
else
    cargo build --release --locked -q -p orbpose-host --bin orbpose
    orbpose=("${CARGO_TARGET_DIR:-target}/release/orbpose")
fi
reports="$work/reports"
mkdir -p "$work/sets" "$work/nets" "$reports"

# Data: the training split of train-vipe.sh, the test split (seed 2) in
# each condition.
[ -f "$train_work/train/manifest.json" ] ||
    "${orbpose[@]}" render --out "$train_work/train" --split train --seed 1 --downscale 4
for condition in normal dark-scene overexposure dark gaussian poisson; do
    set_name=$condition
    [ "$condition" = normal ] && set_name=test
    [ -f "$work/sets/$set_name/manifest.json" ] || "${orbpose[@]}" render --out "$work/sets/$set_name" \
        --split test --seed 2 --condition "$condition" --downscale 4 --quiet "${count_args[@]}"
done

# Blobs are NAME.int8.blob: their manifests (NAME.int8.json) must not
# overwrite the checkpoints' training sidecars (NAME.json), which --resume
# reads.
# Fusion networks: the shipped one (trained FUSION_EPOCHS=3 on 384 pairs),
# and one without ECA trained on the same budget.
[ -f "$work/nets/fusion.safetensors" ] || cp weights/checkpoints/vipe-fusion.safetensors "$work/nets/fusion.safetensors"
quantize_fusion() { # name model
    [ -f "$work/nets/$1.int8.blob" ] || "${orbpose[@]}" quantize --model "$2" \
        --checkpoint "$work/nets/$1.safetensors" --calibration "$train_work/train" --out "$work/nets/$1.int8.blob"
}
"${orbpose[@]}" train --stage fusion --model vipe-fusion-no-eca --data "$train_work/train" --limit "$fusion_pairs" \
    --epochs "$fusion_epochs" --out "$work/nets/fusion-no-eca.safetensors" --resume
quantize_fusion fusion vipe-fusion
quantize_fusion fusion-no-eca vipe-fusion-no-eca

fusion_model() { if [ "$1" = fusion-no-eca ]; then echo vipe-fusion-no-eca; else echo vipe-fusion; fi; }

# Pose networks: VARIANT MODEL INPUT FUSION-NET
pose_net() {
    local fusion_args=()
    [ "$3" = fused ] && fusion_args=(--fusion "$work/nets/$4.safetensors" --fusion-model "$(fusion_model "$4")")
    "${orbpose[@]}" train --stage pose --model "$2" --input "$3" "${fusion_args[@]}" --data "$train_work/train" \
        --limit "$pairs" --epochs "$epochs" --lr "$lr" --position-weight "$position_weight" --out "$work/nets/$1.safetensors" --resume
    [ -f "$work/nets/$1.int8.blob" ] || "${orbpose[@]}" quantize --model "$2" --input "$3" "${fusion_args[@]}" \
        --checkpoint "$work/nets/$1.safetensors" --calibration "$train_work/train" --out "$work/nets/$1.int8.blob"
}
# Evaluations: VARIANT MODEL INPUT FUSION-NET SET...
evaluate() {
    local variant=$1 model=$2 input=$3 fusion=$4
    shift 4
    for set_name in "$@"; do
        for precision in float int8; do
            local out="$reports/$variant.$set_name.$precision.json"
            [ -f "$out" ] && continue
            local nets=(--pose-blob "$work/nets/$variant.int8.blob" --pose-checkpoint "$work/nets/$variant.safetensors"
                --pose-model "$model")
            [ "$input" = fused ] && nets+=(--fusion-blob "$work/nets/$fusion.int8.blob"
                --fusion-checkpoint "$work/nets/$fusion.safetensors" --fusion-model "$(fusion_model "$fusion")")
            "${orbpose[@]}" eval --data "$work/sets/$set_name" --limit "$eval_pairs" --precision "$precision" \
                --input "$input" "${nets[@]}" --json >"$out.tmp"
            mv "$out.tmp" "$out"
        done
    done
}

all_sets=(test dark-scene overexposure dark gaussian poisson)
variants=${VARIANTS:-full visible infrared no-eca no-msf m5 m7 m11}
while read -r variant model input fusion sets; do
    [[ " $variants " == *" $variant "* ]] || continue
    pose_net "$variant" "$model" "$input" "$fusion"
    # shellcheck disable=SC2086
    evaluate "$variant" "$model" "$input" "$fusion" $sets
done <<EOF
full     vipe-pose        fused    fusion        ${all_sets[*]}
visible  vipe-pose        visible  -             ${all_sets[*]}
infrared vipe-pose        infrared -             test
no-eca   vipe-pose        fused    fusion-no-eca test dark-scene
no-msf   vipe-pose-no-msf fused    fusion        test dark-scene
m5       vipe-pose-m5     fused    fusion        test
m7       vipe-pose-m7     fused    fusion        test
m11      vipe-pose-m11    fused    fusion        test
EOF

cat >"$reports/settings.json" <<EOF
{"pose_epochs": $epochs, "pose_training_pairs": $pairs, "pose_lr": "$lr", "position_weight": $position_weight, "fusion_epochs": $fusion_epochs,
 "fusion_training_pairs": $fusion_pairs, "eval_pairs_per_set": $eval_pairs, "train_split_seed": 1,
 "test_split_seed": 2, "variants": "$variants", "commit": "$(git rev-parse --short HEAD)"}
EOF
mkdir -p docs
"${orbpose[@]}" results "$reports" --out docs/results.md
echo "wrote docs/results.md"
