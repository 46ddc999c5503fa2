#!/usr/bin/env bash
# The VIPE paper's tables on BVPE-synth, regenerated into docs/results.md:
# input visible / IR / fused (Table 5), the no-fusion / no-ECA / no-MSF
# ablation on the normal and dark-scene sets (Table 6), M in {5, 7, 9, 11}
# (Table 7) and the four perturbations, visible-only against fused
# (Table 9), each in float and int8.
#
# Protocol. Trained from scratch, a variant needs the shipped network's
# budget (30 epochs on 17,900 pairs, about 9 h here) to learn enough for
# its row to mean anything: at 3 epochs on 2,900 pairs every row was about
# 24 deg. So by default every pose network starts from the shipped pose
# weights (`train --init`), taking over each layer its description shares
# with them (all of them for the input and no-ECA variants; all but the
# orientation head for M = 5, 7, 11; all but the three single-branch
# ConvBlocks for no-MSF), and is fine-tuned for the same EPOCHS on the
# shipped training pairs at the shipped last learning rate. The fused row
# is the shipped network fine-tuned the same way, so that every row has
# had the same training; the shipped network itself (the mean of four
# epochs' weights, which one more epoch does not reproduce) is evaluated as
# it ships, as a reference above the tables (variant `shipped`). Rows
# therefore say how well each variant does given VIPE's trained weights,
# which favours the variants closest to VIPE; INIT=none trains from
# scratch instead.
# The no-ECA fusion network is trained from scratch on the shipped fusion
# budget (3 epochs, 384 pairs), which is small.
#
#   WORK          scratch folder (default target/results: it survives where
#                 /tmp may not, and every step is resumed from it)
#   TRAIN_WORK    folder of scripts/train-vipe.sh (default /tmp/orbpose-train),
#                 whose train15k and dark-train sets are reused (rendered if
#                 missing)
#   INIT          pose checkpoint every variant starts from (default
#                 weights/checkpoints/vipe-pose.safetensors); none: seeded
#   EPOCHS        pose epochs a variant trains (default 1)
#   PAIRS         training pairs a variant trains on (default: all 17,900)
#   LR            pose learning rate (default 8e-5: the shipped run's last)
#   POSITION_WEIGHT  weight of the position terms of the pose loss
#                 (default 100, as shipped; the paper's loss is 1)
#   CALIBRATION_IMAGES  pairs that calibrate and bias-correct each pose
#                 network's quantisation (default 256, as shipped)
#   REFIT_PAIRS   training pairs each pose network's batch norms are
#                 measured on (precise BN) and its XY and Z heads then
#                 re-centred on after training (`orbpose refit-heads
#                 --precise-bn`; default 4096; 0: neither). One epoch ends
#                 on running statistics of its last few dozen batches: the
#                 visible-only variant's made it 28.9 deg wrong on its own
#                 training pairs; measured, it does 5.12 deg on the test
#                 split.
#   FUSION_EPOCHS fusion epochs of the no-ECA fusion net (default 3, as shipped)
#   FUSION_PAIRS  its training pairs (default 384, as shipped)
#   EVAL_PAIRS    pairs of each evaluation set (default: all of it, 730;
#                 600 for the dark scene)
#   RENDER_COUNT  pairs to render per evaluation set (default: the split's
#                 full size)
#   VARIANTS      the variants to run, e.g. "full visible infrared"
#                 (default: shipped and all eight; the others' cells stay
#                 empty)
#   ORBPOSE       an orbpose binary to run (default: build the release one)
#
# Resumable: trained checkpoints, blobs and reports already in WORK are kept
# (delete WORK/nets and WORK/reports after changing the settings).
set -euo pipefail
cd "$(dirname "$0")/.."

work=${WORK:-target/results}
train_work=${TRAIN_WORK:-/tmp/orbpose-train}
init=${INIT:-weights/checkpoints/vipe-pose.safetensors}
epochs=${EPOCHS:-1}
limit_args=()
[ -n "${PAIRS:-}" ] && limit_args=(--limit "$PAIRS")
calibration_images=${CALIBRATION_IMAGES:-256}
fusion_epochs=${FUSION_EPOCHS:-3}
fusion_pairs=${FUSION_PAIRS:-384}
eval_pairs=${EVAL_PAIRS:-730}
count_args=()
[ -n "${RENDER_COUNT:-}" ] && count_args=(--count "$RENDER_COUNT")
lr=${LR:-8e-5}
position_weight=${POSITION_WEIGHT:-100}
refit_pairs=${REFIT_PAIRS:-4096}
if [ -n "${ORBPOSE:-}" ]; then
    orbpose=("$ORBPOSE")
else
    cargo build --release --locked -q -p orbpose-host --bin orbpose
    orbpose=("${CARGO_TARGET_DIR:-target}/release/orbpose")
fi
reports="$work/reports"
mkdir -p "$work/sets" "$work/nets" "$reports"

# Data: the shipped network's training pairs (the renders of
# train-vipe.sh: the training split, seed 1, and dark scenes, seed 5), the
# test split (seed 2) in each condition.
[ -f "$train_work/train15k/manifest.json" ] || "${orbpose[@]}" render --out "$train_work/train15k" --split train \
    --seed 1 --count 14900 --downscale 4
[ -f "$train_work/dark-train/manifest.json" ] || "${orbpose[@]}" render --out "$train_work/dark-train" --split train \
    --condition dark-scene --seed 5 --count 3000 --downscale 4 --quiet
training=(--data "$train_work/train15k" --data "$train_work/dark-train")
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
# and one without ECA trained on the same budget. The training split's
# first pairs are train15k's (the same seed).
[ -f "$work/nets/fusion.safetensors" ] || cp weights/checkpoints/vipe-fusion.safetensors "$work/nets/fusion.safetensors"
quantize_fusion() { # name model
    [ -f "$work/nets/$1.int8.blob" ] || "${orbpose[@]}" quantize --model "$2" \
        --checkpoint "$work/nets/$1.safetensors" --calibration "$train_work/train15k" --out "$work/nets/$1.int8.blob"
}
"${orbpose[@]}" train --stage fusion --model vipe-fusion-no-eca --data "$train_work/train15k" --limit "$fusion_pairs" \
    --epochs "$fusion_epochs" --out "$work/nets/fusion-no-eca.safetensors" --resume
quantize_fusion fusion vipe-fusion
quantize_fusion fusion-no-eca vipe-fusion-no-eca

fusion_model() { if [ "$1" = fusion-no-eca ]; then echo vipe-fusion-no-eca; else echo vipe-fusion; fi; }
# The files of a fusion network: FUSION-NET EXTENSION (int8.blob or
# safetensors); `shipped` is the one in weights/.
fusion_file() {
    case "$1.$2" in
    shipped.int8.blob) echo weights/blobs/vipe-fusion.blob ;;
    shipped.safetensors) echo weights/checkpoints/vipe-fusion.safetensors ;;
    *) echo "$work/nets/$1.$2" ;;
    esac
}

init_args=()
[ "$init" != none ] && init_args=(--init "$init" --init-model vipe-pose)
# The float pose network a variant ships: the trained one, its batch
# norms measured and heads re-centred unless REFIT_PAIRS is 0.
# The `shipped` variant is the pose network in weights/, evaluated as it
# ships (no fine-tuning): the reference the fine-tuned rows are read against.
pose_checkpoint() {
    if [ "$1" = shipped ]; then
        echo weights/checkpoints/vipe-pose.safetensors
    elif [ "$refit_pairs" -gt 0 ]; then
        echo "$work/nets/$1.refit.safetensors"
    else
        echo "$work/nets/$1.safetensors"
    fi
}
pose_blob() { if [ "$1" = shipped ]; then echo weights/blobs/vipe-pose.blob; else echo "$work/nets/$1.int8.blob"; fi; }
# Pose networks: VARIANT MODEL INPUT FUSION-NET; trained, re-centred and
# quantised as the shipped network's last epochs were: a fused variant sees
# the images its fusion network's int8 blob makes, as on board.
pose_net() {
    local fusion_args=() ck
    ck=$(pose_checkpoint "$1")
    [ "$3" = fused ] && fusion_args=(--fusion-blob "$work/nets/$4.int8.blob")
    "${orbpose[@]}" train --stage pose --model "$2" --input "$3" "${fusion_args[@]}" "${training[@]}" \
        "${limit_args[@]}" --epochs "$epochs" --lr "$lr" --position-weight "$position_weight" "${init_args[@]}" \
        --out "$work/nets/$1.safetensors" --resume
    [ -f "$ck" ] || "${orbpose[@]}" refit-heads --model "$2" --input "$3" "${fusion_args[@]}" "${training[@]}" \
        --pairs "$refit_pairs" --precise-bn --checkpoint "$work/nets/$1.safetensors" --out "$ck"
    [ -f "$work/nets/$1.int8.blob" ] || "${orbpose[@]}" quantize --model "$2" --input "$3" "${fusion_args[@]}" \
        --checkpoint "$ck" --calibration "$train_work/train15k" \
        --images "$calibration_images" --bias-correction --out "$work/nets/$1.int8.blob"
}
# Evaluations: VARIANT MODEL INPUT FUSION-NET SET...
evaluate() {
    local variant=$1 model=$2 input=$3 fusion=$4
    shift 4
    for set_name in "$@"; do
        for precision in float int8; do
            local out="$reports/$variant.$set_name.$precision.json"
            [ -f "$out" ] && continue
            local nets=(--pose-blob "$(pose_blob "$variant")" --pose-checkpoint "$(pose_checkpoint "$variant")"
                --pose-model "$model")
            [ "$input" = fused ] && nets+=(--fusion-blob "$(fusion_file "$fusion" int8.blob)"
                --fusion-checkpoint "$(fusion_file "$fusion" safetensors)" --fusion-model "$(fusion_model "$fusion")")
            "${orbpose[@]}" eval --data "$work/sets/$set_name" --limit "$eval_pairs" --precision "$precision" \
                --input "$input" "${nets[@]}" --json >"$out.tmp"
            mv "$out.tmp" "$out"
        done
    done
}

all_sets=(test dark-scene overexposure dark gaussian poisson)
variants=${VARIANTS:-shipped full visible infrared no-eca no-msf m5 m7 m11}
while read -r variant model input fusion sets; do
    [[ " $variants " == *" $variant "* ]] || continue
    [ "$variant" = shipped ] || pose_net "$variant" "$model" "$input" "$fusion"
    # shellcheck disable=SC2086
    evaluate "$variant" "$model" "$input" "$fusion" $sets
done <<EOF
shipped  vipe-pose        fused    shipped       ${all_sets[*]}
full     vipe-pose        fused    fusion        ${all_sets[*]}
visible  vipe-pose        visible  -             ${all_sets[*]}
infrared vipe-pose        infrared -             test
no-eca   vipe-pose        fused    fusion-no-eca test dark-scene
no-msf   vipe-pose-no-msf fused    fusion        test dark-scene
m5       vipe-pose-m5     fused    fusion        test
m7       vipe-pose-m7     fused    fusion        test
m11      vipe-pose-m11    fused    fusion        test
EOF

if [ "$init" = none ]; then
    protocol="every pose network trained from seeded weights"
else
    protocol="every pose network fine-tuned from $init (train --init: the layers it shares with vipe-pose), the fused row included, so that every row has had the same training; this favours the variants closest to VIPE. The layers a variant does not share start from seeded weights and get only that fine-tuning ($epochs epoch(s) at lr $lr): the three single-branch ConvBlocks of no-MSF and the orientation head of M = 5, 7, 11, whose rows therefore say how far that budget takes a new layer, not what the variant reaches trained in full; the no-ECA row reads a fusion network trained from scratch on the shipped fusion budget"
fi
cat >"$reports/settings.json" <<EOF
{"protocol": "$protocol",
 "pose_epochs": $epochs, "pose_training_pairs": "${PAIRS:-all}", "pose_training_sets": "train15k (seed 1) + dark-train (seed 5)",
 "pose_lr": "$lr", "position_weight": $position_weight, "refit_pairs": $refit_pairs,
 "precise_bn": $([ "$refit_pairs" -gt 0 ] && echo true || echo false),
 "calibration_images": $calibration_images,
 "fusion_epochs": $fusion_epochs, "fusion_training_pairs": $fusion_pairs, "eval_pairs_per_set": $eval_pairs,
 "test_split_seed": 2, "variants": "$variants", "commit": "$(git rev-parse --short HEAD)"}
EOF
mkdir -p docs
"${orbpose[@]}" results "$reports" --out docs/results.md
echo "wrote docs/results.md"
