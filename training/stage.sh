#!/usr/bin/env bash
# One stage of a training lineage: what every training/*/*/stage-*.sh runs (each is its stage's record, a header
# comment saying why it was run and one call of this script).
#
#   training/stage.sh [--fresh-ok] [--init-when-fresh CKPT] [--convert PY] \
#       PRESET RUN ITERATIONS [START ...] -- [TRAIN ARGS ...]
#
# From the repository root (wherever it is called from), with PYTHONPATH the root:
#   1. Only when START checkpoints are given: mkdir -p runs/RUN/checkpoints, then, unless
#      runs/RUN/checkpoints/latest.pt exists, seed it from the first START that exists, in the order given (the
#      stage's own kept checkpoint first, then the one it began from): `cp START runs/RUN/checkpoints/latest.pt`.
#      None of them existing is an error (exit 1), unless --fresh-ok.
#   2. .venv/bin/python -m prior_cli train --preset PRESET --out runs/RUN --iterations ITERATIONS [TRAIN ARGS ...]
#        >> runs/RUN.log 2>&1
#      TRAIN ARGS are passed as they are (`--resume` included: a stage that resumes says so).
#
# Options (before PRESET):
#   --fresh-ok            no START existing is not an error: nothing is seeded (the trainer starts fresh).
#   --init-when-fresh CKPT
#                         implies --fresh-ok; when there is no runs/RUN/checkpoints/latest.pt after step 1, each
#                         `--resume` of TRAIN ARGS is replaced by `--init CKPT` (new weights from CKPT, iteration 0).
#   --convert PY          a START after the first is not copied but converted:
#                         `.venv/bin/python PY START runs/RUN/checkpoints/latest.pt` (e.g. to change the checkpoint
#                         the stage began from); the first START, the stage's own kept checkpoint, is copied.
#
# Environment:
#   PRIOR_STAGE_DRY_RUN=1  print what would run (the seeding and the train command, one line each, shell-quoted)
#                          and run nothing, create nothing; the exit status is the one the run would have up to
#                          the train command (1 when no START exists and --fresh-ok is not given). 0 or unset: run.
#   PRIOR_STAGE_ROOT=DIR   the repository root to run in (default: the folder above this script's); for tests.
#
# Exit 2: a usage error (a missing `--`, a non-integer ITERATIONS, an unknown option).
set -euo pipefail

usage="usage: training/stage.sh [--fresh-ok] [--init-when-fresh CKPT] [--convert PY] PRESET RUN ITERATIONS [START ...] -- [TRAIN ARGS ...]"
die_usage() { echo "stage.sh: $1" >&2; echo "$usage" >&2; exit 2; }

case "${PRIOR_STAGE_DRY_RUN:-0}" in
  0) dry=0 ;;
  1) dry=1 ;;
  *) die_usage "PRIOR_STAGE_DRY_RUN must be 1 (dry run) or 0/unset (run), got '${PRIOR_STAGE_DRY_RUN}'" ;;
esac

fresh_ok=0 init_when_fresh="" convert=""
while [ $# -gt 0 ]; do
  case "$1" in
    --fresh-ok) fresh_ok=1; shift ;;
    --init-when-fresh)
      [ $# -ge 2 ] && [ -n "$2" ] || die_usage "--init-when-fresh needs a checkpoint"
      init_when_fresh=$2; fresh_ok=1; shift 2 ;;
    --convert)
      [ $# -ge 2 ] && [ -n "$2" ] || die_usage "--convert needs a Python script"
      convert=$2; shift 2 ;;
    --) die_usage "PRESET RUN ITERATIONS come before '--'" ;;
    -*) die_usage "unknown option '$1'" ;;
    *) break ;;
  esac
done

[ $# -ge 3 ] || die_usage "PRESET, RUN and ITERATIONS are required"
preset=$1 name=$2 iterations=$3
shift 3
[ -n "$preset" ] || die_usage "PRESET is empty"
[ -n "$name" ] || die_usage "RUN is empty"
[[ "$iterations" =~ ^[0-9]+$ ]] || die_usage "ITERATIONS must be a non-negative integer, got '$iterations'"

starts=()
while [ $# -gt 0 ] && [ "$1" != -- ]; do starts+=("$1"); shift; done
[ $# -gt 0 ] || die_usage "missing '--' between the START checkpoints and the train arguments"
shift
train_args=("$@")

if [ -n "$init_when_fresh" ]; then
  found=0
  for a in ${train_args[@]+"${train_args[@]}"}; do [ "$a" != --resume ] || found=1; done
  [ "$found" = 1 ] || die_usage "--init-when-fresh needs a --resume in the train arguments to replace"
fi

if [ -n "${PRIOR_STAGE_ROOT:-}" ]; then cd "$PRIOR_STAGE_ROOT"; else cd "$(dirname "${BASH_SOURCE[0]}")/.."; fi
export PYTHONPATH="$PWD"

run=runs/$name
latest=$run/checkpoints/latest.pt

# print one line, each word shell-quoted (printf -v: no subshell a word)
show() { local out="" w q; for w in "$@"; do printf -v q '%q' "$w"; out+="${out:+ }$q"; done; printf '%s\n' "$out"; }

if [ "$dry" = 1 ]; then
  echo "# dry run (PRIOR_STAGE_DRY_RUN=1): nothing is run or created"
  show cd "$PWD"
  printf -v q '%q' "$PWD"; echo "export PYTHONPATH=$q"
fi

have_latest=0
if [ ${#starts[@]} -gt 0 ]; then
  if [ "$dry" = 1 ]; then show mkdir -p "$run/checkpoints"; else mkdir -p "$run/checkpoints"; fi
  if [ -f "$latest" ]; then
    have_latest=1
    [ "$dry" = 0 ] || echo "# $latest exists: no seeding"
  else
    chosen="" i=0
    for s in "${starts[@]}"; do
      if [ -f "$s" ]; then chosen=$s; break; fi
      [ "$dry" = 0 ] || echo "# start $s: not there"
      i=$((i + 1))
    done
    if [ -z "$chosen" ]; then
      if [ "$fresh_ok" = 0 ]; then
        echo "stage.sh: none of the start checkpoints exists, nothing to seed $latest from:$(printf ' %q' "${starts[@]}")" >&2
        exit 1
      fi
      [ "$dry" = 0 ] || echo "# no start checkpoint: nothing seeded"
    else
      have_latest=1
      if [ -n "$convert" ] && [ "$i" -gt 0 ]; then seed=(.venv/bin/python "$convert" "$chosen" "$latest")
      else seed=(cp "$chosen" "$latest"); fi
      if [ "$dry" = 1 ]; then show "${seed[@]}"; else "${seed[@]}"; fi
    fi
  fi
elif [ "$dry" = 1 ]; then
  echo "# no START given: no seeding"
fi

if [ -n "$init_when_fresh" ] && [ "$have_latest" = 0 ] && [ ! -f "$latest" ]; then
  replaced=()
  for a in "${train_args[@]}"; do
    if [ "$a" = --resume ]; then replaced+=(--init "$init_when_fresh"); else replaced+=("$a"); fi
  done
  train_args=("${replaced[@]}")
fi

cmd=(.venv/bin/python -m prior_cli train --preset "$preset" --out "$run" --iterations "$iterations" ${train_args[@]+"${train_args[@]}"})
if [ "$dry" = 1 ]; then
  if [ ${#starts[@]} -eq 0 ] && [ ! -d "$(dirname "$run.log")" ]; then  # a run would fail at the redirection
    echo "stage.sh: $(dirname "$run.log")/ does not exist, the log $run.log could not be opened" >&2
    exit 1
  fi
  printf -v q '%q' "$run.log"; printf '%s >> %s 2>&1\n' "$(show "${cmd[@]}")" "$q"
  exit 0
fi
"${cmd[@]}" >> "$run.log" 2>&1
