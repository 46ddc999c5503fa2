#!/usr/bin/env bash
# Renders BVPE-synth, trains VIPE (fusion, then pose), quantises both
# networks, evaluates the int8 pipeline on a held-out test split and writes
# the shipped blobs with their manifests into weights/blobs/.
#
#   WORK                 scratch folder (default /tmp/orbpose-train)
#   FUSION_EPOCHS        fusion epochs (default 3)
#   FUSION_PAIRS         training pairs the fusion stage uses (default 384)
#   POSE_EPOCHS          pose epochs (default 8)
#   POSE_LR              pose learning rate (default 5e-4: the paper's 1e-4
#                        needs far more epochs than a 2-core session has)
#
# Every stage checkpoints after each epoch and is resumed when the script is
# run again, so it can be stopped at any time. Seeds: training split seed 1,
# test split seed 2 (never used in training), weights and shuffling seed 1.
set -euo pipefail
cd "$(dirname "$0")/.."

work=${WORK:-/tmp/orbpose-train}
fusion_epochs=${FUSION_EPOCHS:-3}
fusion_pairs=${FUSION_PAIRS:-384}
pose_epochs=${POSE_EPOCHS:-8}
pose_lr=${POSE_LR:-5e-4}
orbpose=(cargo run --locked -q -p orbpose-host --bin orbpose --)
mkdir -p "$work" weights/blobs

[ -f "$work/train/manifest.json" ] || "${orbpose[@]}" render --out "$work/train" --split train --seed 1 --downscale 4
[ -f "$work/test/manifest.json" ] || "${orbpose[@]}" render --out "$work/test" --split test --seed 2 --downscale 4

"${orbpose[@]}" train --stage fusion --data "$work/train" --limit "$fusion_pairs" --epochs "$fusion_epochs" \
    --out "$work/fusion.safetensors" --resume
"${orbpose[@]}" train --stage pose --fusion "$work/fusion.safetensors" --data "$work/train" --epochs "$pose_epochs" \
    --lr "$pose_lr" --out "$work/pose.safetensors" --resume

# The float checkpoints ship beside the blobs (the float column of the
# evaluation, and what the blobs were quantised from).
mkdir -p weights/checkpoints
cp "$work/fusion.safetensors" weights/checkpoints/vipe-fusion.safetensors
cp "$work/pose.safetensors" weights/checkpoints/vipe-pose.safetensors
ckpt=weights/checkpoints
"${orbpose[@]}" quantize --model vipe-fusion --checkpoint "$ckpt/vipe-fusion.safetensors" --calibration "$work/train" \
    --out weights/blobs/vipe-fusion.blob
"${orbpose[@]}" quantize --model vipe-pose --checkpoint "$ckpt/vipe-pose.safetensors" --calibration "$work/train" \
    --fusion "$ckpt/vipe-fusion.safetensors" --out weights/blobs/vipe-pose.blob
# The figures the accuracy regression test holds the shipped weights to.
[ -f "$work/render64/manifest.json" ] || "${orbpose[@]}" render --out "$work/render64" --split test --seed 3 --count 64 \
    --downscale 4 --quiet
blobs=(--fusion-blob weights/blobs/vipe-fusion.blob --pose-blob weights/blobs/vipe-pose.blob)
"${orbpose[@]}" eval --data "$work/test" "${blobs[@]}" --json >weights/blobs/vipe-eval-test.json
"${orbpose[@]}" eval --data data/samples "${blobs[@]}" --json >weights/blobs/vipe-eval-samples.json
"${orbpose[@]}" eval --data "$work/render64" "${blobs[@]}" --json >weights/blobs/vipe-eval-render64.json
# The same test pairs in float, and the dark scene (BVPE-Dark) in int8.
"${orbpose[@]}" eval --data "$work/test" --precision float --fusion-checkpoint "$ckpt/vipe-fusion.safetensors" \
    --pose-checkpoint "$ckpt/vipe-pose.safetensors" --json >weights/blobs/vipe-eval-test-float.json
[ -f "$work/dark/manifest.json" ] || "${orbpose[@]}" render --out "$work/dark" --split test --seed 2 \
    --condition dark-scene --downscale 4 --quiet
"${orbpose[@]}" eval --data "$work/dark" "${blobs[@]}" --json >weights/blobs/vipe-eval-dark.json
"${orbpose[@]}" eval --data "$work/test" "${blobs[@]}"
