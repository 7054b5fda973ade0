#!/usr/bin/env bash
# horizon-3d: copy the runs in progress (config.json, metrics.csv, clusters.jsonl) into
# docs/horizon/unfinished/<experiment>/<method>/seed<N>/, to commit while a stretch runs: a run in
# progress dies with its machine, and its rows so far are then all that is left of it. The copy
# is never restored into a sweep (the archive is docs/horizon/runs and docs/horizon/probe); when
# the run finishes and is archived, delete its copy. Usage: docs/horizon/snapshot-unfinished.sh [EXP ...]
set -eu
REPO=$(git -C "$(dirname "$0")" rev-parse --show-toplevel)
OUT=$REPO/docs/horizon/unfinished
[ $# -gt 0 ] || set -- /work/exp/horizon-3d /work/exp/horizon-probe
for exp in "$@"; do
  for run in "$exp"/sweep-*/*/seed*; do
    [ -f "$run/metrics.csv" ] && [ ! -e "$run/DONE" ] || continue
    dest=$OUT/$(basename "$exp")/$(basename "$(dirname "$run")")/$(basename "$run")
    mkdir -p "$dest"
    for f in config.json metrics.csv clusters.jsonl; do
      [ -f "$run/$f" ] && cp "$run/$f" "$dest/$f"
    done
    echo "$dest: epoch $(tail -n1 "$run/metrics.csv" | cut -d, -f1)"
  done
done
