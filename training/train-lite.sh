#!/usr/bin/env bash
# Trains the shipped `lite` model from scratch, stage by stage (see training/README.md).
# Each training stage resumes from its checkpoints when run again after an interruption.
set -euo pipefail
cd "$(dirname "$0")/.."
train() { cargo xtask train --config "training/configs/$1.toml" "${@:2}"; }
resume_flag() { [ -d "training/runs/$1/checkpoints" ] && echo --resume || true; }
train lite-1-magicpoint $(resume_flag lite-1-magicpoint)
[ -f training/runs/lite-2-label/index.tsv ] || train lite-2-label
train lite-3-joint-maml $(resume_flag lite-3-joint-maml)
# The ablation without MAML (the paper's "Ours2"), same losses and iterations.
train lite-3-joint-plain $(resume_flag lite-3-joint-plain)
