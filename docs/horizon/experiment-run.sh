#!/usr/bin/env bash
# horizon-3d (issue 34, parts 4-5): one session's stretch. Run from anywhere, as
#   setsid nohup docs/horizon/experiment-run.sh TAG "METHOD_KEY METHOD_KEY" > /work/exp/h3d.out 2>&1 < /dev/null &
# It (1) makes the frozen checkout of TAG (a tag or a commit) outside the work tree (git worktree +
# its own .venv) unless it is there, (2) restores the runs archived in the repository
# (docs/horizon/runs) into the sweep folder, so they are skipped, (3) trains the first unfinished
# seed of each method given (a method given twice: its first two), side by side (one torch thread
# each, one sweep of 2 workers), and (4) archives every run as it finishes into docs/horizon/runs
# (commit it). Each stretch's start and end, the CPU and the commit go to
# docs/horizon/experiment-wall.log. Re-running the same command resumes from checkpoints while the
# machine lives. HORIZON_PRESET, HORIZON_EXP, HORIZON_ARCHIVE and HORIZON_WALL change the preset,
# the folder outside the work tree, the archive and the log (the oracle probe:
# HORIZON_PRESET=horizon-probe HORIZON_EXP=/work/exp/horizon-probe HORIZON_ARCHIVE=docs/horizon/probe).
set -u
TAG=${1:?usage: experiment-run.sh TAG "METHOD_KEY ..."}
METHODS=${2:?give the method keys to advance, e.g. "countbased-a1 grim-countbased-a1"}
REPO=$(git -C "$(dirname "$0")" rev-parse --show-toplevel)
EXP=${HORIZON_EXP:-/work/exp/horizon-3d}
PRESET=${HORIZON_PRESET:-horizon-3d}  # another preset only to try the script (smoke-2d)
SRC=$EXP/src-$TAG
ARCHIVE=${HORIZON_ARCHIVE:-$REPO/docs/horizon/runs}
case $ARCHIVE in /*) ;; *) ARCHIVE=$REPO/$ARCHIVE ;; esac  # relative: to the repository
SWEEP=$EXP/sweep
WALL=${HORIZON_WALL:-$REPO/docs/horizon/experiment-wall.log}  # every stretch of the experiment, kept in the repository
mkdir -p "$EXP" "$ARCHIVE"
if [ ! -x "$SRC/.venv/bin/grimgep" ]; then
  git -C "$REPO" worktree add --detach "$SRC" "$TAG" && make -C "$SRC" setup > "$EXP/setup-$TAG.log" 2>&1 || { echo "setup of $TAG failed: $EXP/setup-$TAG.log"; exit 1; }
fi
G=$SRC/.venv/bin/grimgep
[ -n "$(ls -A "$ARCHIVE" 2>/dev/null)" ] && $G archive "$ARCHIVE" "$SWEEP" --restore
# the first unfinished seed of each method given, not picked yet (a key given twice: its next two seeds)
todo=()
for m in $METHODS; do
  for s in 0 1 2 3; do
    if [ ! -e "$SWEEP/$m/seed$s/DONE" ] && [[ " ${todo[*]} " != *" $m:$s "* ]]; then todo+=("$m:$s"); break; fi
  done
done
[ ${#todo[@]} -gt 0 ] || { echo "every seed of $METHODS is finished"; exit 0; }
line="$(date -u +%FT%TZ) start $TAG $(git -C "$SRC" rev-parse --short HEAD) ${todo[*]} |$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2)"
echo "$line" | tee -a "$EXP/wall.log" >> "$WALL"
top=0
for ms in "${todo[@]}"; do s=${ms##*:}; [ $((s + 1)) -gt $top ] && top=$((s + 1)); done
# one driver per sweep folder (the sweep's lock): both runs in one local pool of 2 workers
$G sweep $PRESET --methods $METHODS --seeds $top --out "$SWEEP" --backend local --jobs 2 > "$EXP/sweep.out" 2>&1 &
sweep=$!
archived=""
while :; do  # archive each run as it finishes
  alive=1; kill -0 $sweep 2>/dev/null || alive=0
  for ms in "${todo[@]}"; do
    m=${ms%%:*}; s=${ms##*:}
    if [ -e "$SWEEP/$m/seed$s/DONE" ] && [[ " $archived " != *" $ms "* ]]; then
      $G archive "$SWEEP" "$ARCHIVE" && archived="$archived $ms" && \
        echo "$(date -u +%FT%TZ) end $m seed$s" | tee -a "$EXP/wall.log" >> "$WALL"
    fi
  done
  [ $alive = 1 ] || break
  sleep 60
done
wait $sweep; rc=$?
echo "$(date -u +%FT%TZ) sweep exit $rc" | tee -a "$EXP/wall.log" >> "$WALL"
