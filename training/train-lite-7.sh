#!/usr/bin/env bash
# Issue 22: MAML against plain, two seeds each (configs/lite-7-*.toml), from the same start.
# The four runs advance in turns of CHUNK steps (default 250), so that whenever the job stops
# all four stand at about the same step and can be compared. Run again to resume: every run
# resumes from its newest checkpoint. TRAIN="path/to/dkslam-train" runs a built binary instead
# of cargo (so that a background run is not rebuilt under it). The label pools of
# lite-6-label-*.toml come first: their labels (index.tsv, checksums.tsv) are committed and
# their images restored in seconds (`--restore-images`); a pool without labels is labelled (an hour).
set -euo pipefail
cd "$(dirname "$0")/.."
chunk=${CHUNK:-250}
# The last step of all four: 1000 by issue 22's CPU budget (docs/training.md, "lite-7"); the
# configurations' schedules run to 1500.
last=${LAST:-1000}
train() {
  if [ -n "${TRAIN:-}" ]; then "$TRAIN" --config "training/configs/$1.toml" "${@:2}"
  else cargo xtask train --config "training/configs/$1.toml" "${@:2}"; fi
}
for env in bsds500 imagenet urban100 sun-hays80 set14 synth-city-loop synth-room-orbit \
    synth-textureless-corridor synth-fast-motion synth-exposure-jump synth-pure-rotation; do
  pool="training/runs/lite-6-label/$env"
  if [ ! -f "$pool/index.tsv" ]; then train "lite-6-label-$env"
  elif [ ! -f "$pool/checksums.tsv" ] || [ ! -d "$pool/images" ]; then
    train "lite-6-label-$env" --restore-images
  fi
done
for ((until = chunk; until <= last; until += chunk)); do
  for run in maml-s1 plain-s1 maml-s2 plain-s2; do
    resume=""; [ -d "training/runs/lite-7-$run/checkpoints" ] && resume=--resume
    train "lite-7-$run" $resume --until "$until"
  done
done
