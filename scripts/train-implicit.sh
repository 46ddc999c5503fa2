#!/usr/bin/env bash
# Renders the multi-object scenes with ground truth, trains the implicit
# pose network (I-FPN + DP-PnP) and its detector, quantises both, evaluates
# the int8 networks on held-out scenes and writes the shipped blobs with
# their manifests and evaluations into weights/blobs/.
#
#   WORK             scratch folder (default /tmp/orbpose-implicit)
#   MODEL            pose network description (default implicit-pose-deep:
#                    the shipped one; implicit-pose for the shallower one)
#   SCENES           training scenes of every stage but the last
#                    (default 3000)
#   SECOND_SCENES    training scenes of the last stage (default 6000:
#                    the same seed's scenes are keyed by index, so the
#                    first SCENES of them are the earlier stages' scenes)
#   POSE_EPOCHS      pose epochs at the base rate 1e-3 (default 8)
#   SETTLE_EPOCHS    further pose epochs at SETTLE_LR (default 3: the
#                    shipped weights)
#   SETTLE_LR        their base rate (default 2.5e-4: the schedule's x0.8
#                    every 7 epochs makes it 2e-4 from epoch 8)
#   REFINE_EPOCHS    further pose epochs at SETTLE_LR with REFINE_WEIGHTS
#                    (default 16, to epoch 27; the mean of the last AVERAGE
#                    of them, epochs 24-27, starts the fine-tune)
#   REFINE_WEIGHTS   their loss weights, segmentation,implicit,keypoints,pose
#                    (default 1,1,0.05,0.05: L_i at 1, see README)
#   FINETUNE_EPOCHS  epochs of a fresh run from that mean, same weights
#                    (default 12: the shipped weights are the mean of its
#                    last AVERAGE epochs, 9-12)
#   FINETUNE_LR      its base rate (default 1.28e-4, where the refinement
#                    ended; x0.8 after 7 epochs)
#   SECOND_EPOCHS    epochs of a second fresh run from that run's mean, on
#                    SECOND_SCENES (default 5: the shipped weights are the
#                    mean of its last AVERAGE epochs, 2-5)
#   SECOND_LR        its base rate (default 1.024e-4, where the fine-tune
#                    ended)
#   AVERAGE          epochs averaged into each mean (default 4)
#   DETECT_EPOCHS    detector epochs at 1e-3 (default 15: the shipped
#                    weights)
#
# Each stage checkpoints after every epoch and resumes when the script is
# run again. Seeds: training scenes seed 1 (train split), test scenes seed 2
# and the accuracy test's render seed 4 (test split, never used in
# training), weights and shuffling seed 1. The VIPE fusion checkpoint in
# weights/checkpoints/ fuses every pair (scripts/train-vipe.sh makes it).
set -euo pipefail
cd "$(dirname "$0")/.."

work=${WORK:-/tmp/orbpose-implicit}
model=${MODEL:-implicit-pose-deep}
scenes=${SCENES:-3000}
second_scenes=${SECOND_SCENES:-6000}
pose_epochs=${POSE_EPOCHS:-8}
settle_epochs=${SETTLE_EPOCHS:-3}
settle_lr=${SETTLE_LR:-2.5e-4}
refine_epochs=${REFINE_EPOCHS:-16}
refine_weights=${REFINE_WEIGHTS:-1,1,0.05,0.05}
finetune_epochs=${FINETUNE_EPOCHS:-12}
finetune_lr=${FINETUNE_LR:-1.28e-4}
second_epochs=${SECOND_EPOCHS:-5}
second_lr=${SECOND_LR:-1.024e-4}
average=${AVERAGE:-4}
detect_epochs=${DETECT_EPOCHS:-15}
orbpose=(cargo run --release --locked -q -p orbpose-host --bin orbpose --)
ckpt=weights/checkpoints
fusion=(--fusion "$ckpt/vipe-fusion.safetensors")
mkdir -p "$work" weights/blobs
# Every stage but the last trains on the first $scenes training scenes.
first=(--data "$work/train" --limit "$scenes")

gt=(--regions 16 --downscale 4 --quiet)
[ -f "$work/train/manifest.json" ] || "${orbpose[@]}" render --out "$work/train" --split train --seed 1 \
    --count "$second_scenes" --objects multi "${gt[@]}"
[ -f "$work/test-single/manifest.json" ] || "${orbpose[@]}" render --out "$work/test-single" --split test --seed 2 \
    --count 300 --ground-truth "${gt[@]}"
[ -f "$work/test-multi/manifest.json" ] || "${orbpose[@]}" render --out "$work/test-multi" --split test --seed 2 \
    --count 300 --objects multi "${gt[@]}"
[ -f "$work/render40/manifest.json" ] || "${orbpose[@]}" render --out "$work/render40" --split test --seed 4 \
    --count 40 --objects multi "${gt[@]}"
# The pose blob's calibration scenes: training seed 3, which no shipped
# stage trained on (the first 256 of its 6,000-scene render, the same scenes).
[ -f "$work/calib/manifest.json" ] || "${orbpose[@]}" render --out "$work/calib" --split train --seed 3 \
    --count 256 --objects multi "${gt[@]}"

# The paper's loss weights (the defaults) at 1e-3, then at 2e-4: at 1e-3 the
# pose swung from epoch to epoch (int8 single-object ADD 25.0 % after epoch
# 8, 16.3 % after 10); at 2e-4 every epoch improved it.
"${orbpose[@]}" train --stage implicit-pose --model "$model" "${first[@]}" "${fusion[@]}" --epochs "$pose_epochs" \
    --out "$work/pose.safetensors" --resume
"${orbpose[@]}" train --stage implicit-pose --model "$model" "${first[@]}" "${fusion[@]}" \
    --epochs $((pose_epochs + settle_epochs)) --lr "$settle_lr" --out "$work/pose.safetensors" --resume
# Then L_i at weight 1: from epoch 11, one epoch each way, it gave float
# single-object ADD 53.0 % against 47.0 % and an XYZ map 129 mm off against
# 143 mm. The pose still wanders from epoch to epoch (46 % to 60 %), so the
# shipped checkpoint is the mean of the last epochs' weights.
last=$((pose_epochs + settle_epochs + refine_epochs))
"${orbpose[@]}" train --stage implicit-pose --model "$model" "${first[@]}" "${fusion[@]}" \
    --epochs "$last" --lr "$settle_lr" --loss-weights "$refine_weights" \
    --out "$work/pose.safetensors" --resume --keep-epochs
last_epochs() { # STEM LAST: the checkpoints of the last $average epochs to LAST
    for e in $(seq $(($2 - average + 1)) "$2"); do printf '%s.e%02d.safetensors\n' "$1" "$e"; done
}
mapfile -t kept < <(last_epochs "$work/pose" "$last")
"${orbpose[@]}" average --out "$work/pose-mean.safetensors" "${kept[@]}"
# fresh_run NAME INIT EPOCHS LR SEED DATA...: a fresh run from INIT (Adam's
# moments restarted) with the refinement weights, then the mean of its last
# $average epochs as $work/NAME-mean.
fresh_run() {
    local name=$1 init=$2 epochs=$3 lr=$4 seed=$5
    shift 5
    "${orbpose[@]}" train --stage implicit-pose --model "$model" "$@" "${fusion[@]}" --init "$init" \
        --epochs "$epochs" --lr "$lr" --loss-weights "$refine_weights" --seed "$seed" \
        --out "$work/$name.safetensors" --resume --keep-epochs
    mapfile -t kept < <(last_epochs "$work/$name" "$epochs")
    "${orbpose[@]}" average --out "$work/$name-mean.safetensors" "${kept[@]}"
}
# A fresh run from that mean (shuffling seed 5): the selection set's fused
# pose rose from 86.0 / 39.4 % (single / multi) to 86.3 / 41.6 % for the
# mean of its epochs 9-12 (README).
fresh_run finetune "$work/pose-mean.safetensors" "$finetune_epochs" "$finetune_lr" 5 "${first[@]}"
# A second from that mean, on twice the scenes (shuffling seed 7): the
# selection set's fused pose rose from 86.3 / 41.6 % to 88.0 / 44.3 % for
# the mean of its epochs 2-5 (README).
fresh_run second "$work/finetune-mean.safetensors" "$second_epochs" "$second_lr" 7 \
    --data "$work/train" --limit "$second_scenes"
"${orbpose[@]}" train --stage implicit-detect "${first[@]}" "${fusion[@]}" --epochs "$detect_epochs" \
    --out "$work/detect.safetensors" --resume

# The float checkpoints ship beside the blobs, with their sidecars (options,
# per-epoch losses, last command).
cp "$work/second-mean.safetensors" "$ckpt/implicit-pose.safetensors"
cp "$work/second-mean.json" "$ckpt/implicit-pose.json"
cp "$work/detect.safetensors" "$ckpt/implicit-detect.safetensors"
cp "$work/detect.json" "$ckpt/implicit-detect.json"
# The pose network on 256 calibration scenes with bias correction (selection
# set, int8, nine crops: 92.7 / 48.0 % against 92.3 / 45.0 % on the 64 first
# training scenes without it), the detector as it shipped.
"${orbpose[@]}" quantize --model "$model" --checkpoint "$ckpt/implicit-pose.safetensors" "${fusion[@]}" \
    --calibration "$work/calib" --images 256 --bias-correction --out weights/blobs/implicit-pose.blob
"${orbpose[@]}" quantize --model implicit-detect --checkpoint "$ckpt/implicit-detect.safetensors" \
    --calibration "$work/train" "${fusion[@]}" --out weights/blobs/implicit-detect.blob

blob=(--blob weights/blobs/implicit-pose.blob "${fusion[@]}")
"${orbpose[@]}" eval-implicit --data "$work/test-single" "${blob[@]}" --json >weights/blobs/implicit-eval-single.json
"${orbpose[@]}" eval-implicit --data "$work/test-multi" "${blob[@]}" --json >weights/blobs/implicit-eval-multi.json
# The figures host/tests/implicit_accuracy.rs holds the shipped blob to.
"${orbpose[@]}" eval-implicit --data "$work/render40" "${blob[@]}" --json >weights/blobs/implicit-eval-render40.json
"${orbpose[@]}" eval-implicit --data "$work/test-multi" "${blob[@]}" \
    --detector-blob weights/blobs/implicit-detect.blob --json >weights/blobs/implicit-eval-multi-detected.json
"${orbpose[@]}" eval-implicit --data "$work/test-multi" "${blob[@]}" --detector-blob weights/blobs/implicit-detect.blob
