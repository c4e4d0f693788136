#!/usr/bin/env bash
# One model-based ablation run: train +experiment=model_based (or EXPERIMENT) at the paper's 1800
# episodes with greedy evaluations every 100 episodes, then evaluate the last actor on the 256
# comparison starts (seed 7) on the run's own plant ("nominal": with the experiment's disturbance,
# if any); aggregate with
# scripts/model_based_seeds.py.
#
#   scripts/model_based_run.sh NAME SEED [OVERRIDES...]      # -> outputs/model_based/NAME_sSEED
#   EXPERIMENT=model_based_disturbed scripts/model_based_run.sh D2 0
set -euo pipefail
name=$1 seed=$2
shift 2
py=${PYTHON:-.venv/bin/python}
dir=outputs/model_based/${name}_s${seed}
"$py" -m snake_rl.train +experiment="${EXPERIMENT:-model_based}" seed="$seed" "$@" \
    'train.eval_at=[0,100,200,300,400,500,600,700,800,900,1000,1100,1200,1300,1400,1500,1600,1700,1800]' \
    train.progress=false hydra.run.dir="$dir"
"$py" -m snake_rl.evaluation "$dir" --conditions nominal --starts 256 --start-seed 7
