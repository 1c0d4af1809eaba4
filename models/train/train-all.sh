#!/usr/bin/env bash
# Makes every bundled model of models/ from nothing: the default synthetic dataset
# (`sutureformer synth`), the training shards (`sutureformer prepare`), each training or
# distillation run, and the bundle copied to models/<name>/. Resumes whatever is done: a
# finished run (summary.json) is not retrained, an interrupted one continues from its
# checkpoint (train.py / distill.py --resume), a present dataset or shard folder is kept,
# and a bundle is only replaced by its run's own bundle.
#
#   models/train/train-all.sh                 # everything, two runs at a time
#   models/train/train-all.sh teacher-kf6 student-kf6   # some models, one after another,
#                                             # in this order (dependencies first)
#   JOBS=1 models/train/train-all.sh          # one run at a time
#   models/train/train-all.sh --list          # the models and their commands
#
# WORK (default ~/.cache/sutureformer/work) holds the dataset, the shards and the run
# folders; models/<name>/ receives the bundle (model.json, weights, ONNX graphs,
# manifest) and the run's log.csv. Every run uses one torch thread (the presets say
# `threads = 1`), so JOBS=2 uses both cores of the reference machine; a run is
# deterministic for a fixed thread count. Students need their teachers' bundles, so they
# start after every teacher-stage run has finished.
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/../.." && pwd)
WORK=${WORK:-$HOME/.cache/sutureformer/work}
JOBS=${JOBS:-2}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$HOME/.cache/sutureformer/target}
B=$CARGO_TARGET_DIR/release/sutureformer
TRAIN=$ROOT/models/train/train.py
DISTILL=$ROOT/models/train/distill.py

# name | stage | command (relative to the shard folder $T and the run folder $R)
MODELS=(
  "teacher-kf6|1|$TRAIN --preset ours2-kf6"
  "teacher-kf3|1|$TRAIN --preset ours2-kf3 --set lambda_step=0.03"
  "paper-kf6|1|$TRAIN --preset paper-kf6"
  "paper-kf3|1|$TRAIN --preset paper-kf3"
  "no-cql-kf6|1|$TRAIN --preset ours2-kf6 --ablation no-cql"
  "bc-kf6|1|$TRAIN --preset ours2-kf6 --ablation bc"
  "no-vision-kf6|1|$TRAIN --preset ours2-kf6 --ablation no-vision"
  "bc-regress-kf6|1|$TRAIN --preset ours2-kf6 --ablation bc-regress"
  "bc-regress-kf3|1|$TRAIN --preset ours2-kf3 --ablation bc-regress"
  "student-kf6|1|$TRAIN --preset student2-kf6"
  "student-kf3|1|$TRAIN --preset student2-kf3"
)

field() { echo "$1" | cut -d'|' -f"$2"; }

if [[ ${1:-} == --list ]]; then
  for m in "${MODELS[@]}"; do echo "$(field "$m" 1): $(field "$m" 3)"; done
  exit 0
fi
wanted=("$@")
if [[ ${#wanted[@]} -eq 0 ]]; then
  for m in "${MODELS[@]}"; do wanted+=("$(field "$m" 1)"); done
fi
for w in "${wanted[@]}"; do
  found=0
  for m in "${MODELS[@]}"; do [[ $(field "$m" 1) == "$w" ]] && found=1; done
  [[ $found == 1 ]] || { echo "train-all: unknown model '$w' (see --list)" >&2; exit 2; }
done

PY=${PY:-$(EXTRAS=test,plots "$ROOT/models/train/setup-venv.sh" | tail -n 1)/bin/python}
mkdir -p "$WORK/runs"
log() { echo "[train-all $(date -u +%H:%M:%S)] $*"; }

log "building the release CLI"
(cd "$ROOT" && cargo build --release --locked -q -p sutureformer)

if [[ ! -f $WORK/data/dataset.json ]]; then
  log "synth: the default dataset into $WORK/data"
  nice "$B" synth --out "$WORK/data"   # resumes: present trajectories are kept
fi

# The path-only kinematic predictor of each setting (fitted on train, λ on val): the
# `kinematic` baseline and the guidance of the `matched:kinematic` presets (method.md §8.3).
kinematic() { # setting
  local w=$WORK/kinematic/$1.safetensors
  if [[ ! -f $w ]]; then
    log "kinematic fit $1"
    mkdir -p "$WORK/kinematic"
    nice "$B" baseline --data "$WORK/data" --setting "$1" --method kinematic --split val \
      --out "$WORK/kinematic/$1-val.json" --save-weights "$w.tmp"
    mv "$w.tmp" "$w"
  fi
}

# Shards: stride 3 (every ours-* preset), window guidance for the training runs, causal
# for the students (their teachers read the window shards of the same split); every row
# also carries `guidance_kinematic` (out of fold on train rows, prepare --kinematic).
shards() { # setting guidance
  local dir=$WORK/tensors-s3/$1-$2
  if [[ ! -f $dir/val/.complete-kinematic ]]; then
    log "prepare $1 $2"
    rm -rf "$dir"
    nice "$B" prepare --data "$WORK/data" --setting "$1" --guidance "$2" --obs-stride 3 \
      --split train,val --out "$WORK/tensors-s3" --kinematic "$WORK/kinematic/$1.safetensors"
    touch "$dir/val/.complete-kinematic"
  fi
}

run_one() { # name command
  local name=$1 cmd=$2 run=$WORK/runs/$1 lock
  exec {lock}>"$run.lock"   # two train-all processes never train one run at once
  flock -n "$lock" || { log "$name: another train-all is running it"; return 1; }
  if [[ ! -f $run/summary.json ]]; then
    if [[ -f $run/checkpoint.pt ]]; then
      log "$name: resuming"
      # shellcheck disable=SC2086
      nice "$PY" ${cmd%% --preset*} --resume --data "$WORK/tensors-s3" --out "$run" > "$run.log" 2>&1
    else
      log "$name: training"
      rm -rf "$run"
      # shellcheck disable=SC2086
      nice "$PY" $cmd --data "$WORK/tensors-s3" --out "$run" > "$run.log" 2>&1
    fi
  fi
  local dest=$ROOT/models/$name tmp=$ROOT/models/.$name.tmp
  rm -rf "$tmp"
  cp -r "$run/bundle" "$tmp"
  cp "$run/log.csv" "$tmp/log.csv"
  rm -rf "$dest"
  mv "$tmp" "$dest"
  log "$name: done ($(tail -n 1 "$run.log"))"
}

stage() { # stage: run the wanted models of that stage, $JOBS at a time
  local pids=() m name
  for m in "${MODELS[@]}"; do
    name=$(field "$m" 1)
    [[ $(field "$m" 2) == "$1" ]] || continue
    [[ " ${wanted[*]} " == *" $name "* ]] || continue
    while [[ $(jobs -rp | wc -l) -ge $JOBS ]]; do wait -n || true; done
    run_one "$name" "$(field "$m" 3)" &
    pids+=($!)
  done
  local failed=0 p
  for p in "${pids[@]}"; do wait "$p" || failed=1; done
  [[ $failed == 0 ]] || { log "stage $1: a run failed (see $WORK/runs/<name>.log)"; exit 1; }
}

for s in kf6 kf3; do kinematic "$s"; done
for s in kf6 kf3; do shards "$s" window; done
for s in kf6 kf3; do shards "$s" causal; done
if [[ $# -gt 0 ]]; then  # the names given, in their order
  for w in "${wanted[@]}"; do
    for m in "${MODELS[@]}"; do
      [[ $(field "$m" 1) == "$w" ]] && run_one "$w" "$(field "$m" 3)"
    done
  done
else
  stage 1
  stage 2
fi
"$PY" "$ROOT/models/train/plot_curves.py" --models "$ROOT/models" --out "$ROOT/models/curves.png"
log "all done; models/ holds $(du -sh "$ROOT/models" --exclude=train | cut -f1)"
