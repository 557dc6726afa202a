#!/usr/bin/env bash
# The per-sequence work of ba2det as a Slurm job array, then the rest of the run as one dependent job.
#
#   DATA=/shared/kitti/tracking RUN=/shared/runs/kitti CONFIG=configs/ba2det_kitti.toml SHARDS=8 \
#       deploy/slurm.sh            # submits both; prints the two job ids
#
# Job array task I (0 … SHARDS-1) runs `ba2det-train --stage gba --shard I/SHARDS`: the reconstructions (SfM +
# global BA) of the sequences at positions ≡ I mod SHARDS, written into RUN/reconstruction/ on the shared file
# system. The final job waits for every task (afterok) and runs `--stage all` once: it finds every
# reconstruction cached and writes exactly the labels of a single-machine run, then trains the detector.
# DATA may also be a KITTI raw drive folder (DATE/DATE_drive_NNNN_sync), though one drive is one sequence.
# BIN is the folder of the release binaries (`cargo build --release --workspace --locked`); RUN and DATA must
# be on a file system every node sees.
set -euo pipefail

: "${DATA:?set DATA to the dataset folder}"
: "${RUN:?set RUN to the shared run folder}"
: "${CONFIG:=configs/ba2det_kitti.toml}"
: "${SHARDS:=8}"
: "${BIN:=$(pwd)/target/release}"
: "${CPUS:=4}"
: "${TIME:=04:00:00}"

mkdir -p "$RUN/slurm"
array=$(sbatch --parsable \
    --job-name=ba2det-gba-shard \
    --array="0-$((SHARDS - 1))" \
    --cpus-per-task="$CPUS" --time="$TIME" \
    --output="$RUN/slurm/shard-%a.out" \
    --export=ALL,RAYON_NUM_THREADS="$CPUS" \
    --wrap="\"$BIN/ba2det-train\" --stage gba --shard \${SLURM_ARRAY_TASK_ID}/$SHARDS --config \"$CONFIG\" --data \"$DATA\" --run \"$RUN\"")
final=$(sbatch --parsable \
    --job-name=ba2det-all \
    --dependency="afterok:$array" \
    --cpus-per-task="$CPUS" --time="$TIME" \
    --output="$RUN/slurm/all.out" \
    --export=ALL,RAYON_NUM_THREADS="$CPUS" \
    --wrap="\"$BIN/ba2det-train\" --stage all --config \"$CONFIG\" --data \"$DATA\" --run \"$RUN\"")
echo "shards: job array $array (${SHARDS} tasks); final: job $final (after every shard)"
