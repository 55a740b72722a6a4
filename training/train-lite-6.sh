#!/usr/bin/env bash
# Issue 22: pseudo-labels at 240x320 on the real training photographs and the synthetic scene
# families (one pool per environment), then the joint runs of lite-6-*.toml. Every stage resumes
# when run again after an interruption: finished pools are kept, training resumes from its
# newest checkpoint. TRAIN="path/to/dkslam-train" runs a built binary instead of cargo (so that
# a background run is not rebuilt under it); RUNS="plain-base:600 plain-hard" picks the joint
# runs and where each stops (default: the base ablation to 600 steps, then plain-hard).
set -euo pipefail
cd "$(dirname "$0")/.."
train() {
  if [ -n "${TRAIN:-}" ]; then "$TRAIN" --config "training/configs/$1.toml" "${@:2}"
  else cargo xtask train --config "training/configs/$1.toml" "${@:2}"; fi
}
for env in bsds500 imagenet urban100 sun-hays80 set14 synth-city-loop synth-room-orbit \
    synth-textureless-corridor synth-fast-motion synth-exposure-jump synth-pure-rotation; do
  [ -f "training/runs/lite-6-label/$env/index.tsv" ] || train "lite-6-label-$env"
done
for run in ${RUNS:-plain-base:600 plain-hard}; do
  name=${run%%:*}; until=""
  [ "$name" != "$run" ] && until="--until ${run#*:}"
  resume=""; [ -d "training/runs/lite-6-$name/checkpoints" ] && resume=--resume
  train "lite-6-$name" $resume $until
done
