#!/usr/bin/env bash
# horizon-3d (issue 34, parts 4-5): one session's stretch. Run from anywhere, as
#   setsid nohup docs/horizon/experiment-run.sh TAG "METHOD_KEY METHOD_KEY" > /work/exp/h3d.out 2>&1 < /dev/null &
# It (1) makes the frozen checkout of TAG (a tag or a commit) outside the work tree (git worktree +
# its own .venv) unless it is there, (2) restores the runs archived in the repository
# (docs/horizon/runs) into the sweep folders, so they are skipped, (3) trains the first unfinished
# seed of each method given (a method given twice: its first two), side by side (one torch thread
# each; one sweep folder per method, since a sweep goes seed by seed and would start another
# method's lower seeds first), and (4) archives every run as it finishes into docs/horizon/runs
# (commit it). Each stretch's start and end, the CPU and the commit go to
# docs/horizon/experiment-wall.log; a stretch its session left open is closed first (wall_time.py
# --close). Re-running the same command resumes from checkpoints while the machine lives. HORIZON_PRESET, HORIZON_EXP, HORIZON_ARCHIVE and HORIZON_WALL change the preset,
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
WALL=${HORIZON_WALL:-$REPO/docs/horizon/experiment-wall.log}  # every stretch of the experiment, kept in the repository
mkdir -p "$EXP" "$ARCHIVE"
if pgrep -f -- "--out $EXP/sweep-" > /dev/null; then
  echo "a sweep of $EXP is still running (pgrep -af -- '--out $EXP/sweep-'): let it end, or stop it, first"; exit 1
fi
# a stretch its session left open: closed at its runs' last row (before the restore below rewrites the folders)
closing=$(python3 "$REPO/docs/horizon/wall_time.py" "$WALL" --close "$EXP") || { echo "cannot read $WALL"; exit 1; }
[ -z "$closing" ] || echo "$closing" | tee -a "$EXP/wall.log" >> "$WALL"
if [ ! -x "$SRC/.venv/bin/grimgep" ]; then
  # a checkout the machine's restore brought back without its .venv: set up in place
  { [ -e "$SRC/.git" ] || git -C "$REPO" worktree add --detach "$SRC" "$TAG"; } && make -C "$SRC" setup > "$EXP/setup-$TAG.log" 2>&1 || { echo "setup of $TAG failed: $EXP/setup-$TAG.log"; exit 1; }
fi
G=$SRC/.venv/bin/grimgep
sweep_of() { echo "$EXP/sweep-$1"; }  # the sweep folder of method key $1
keys=$(printf '%s\n' $METHODS | awk '!seen[$0]++')  # the method keys given, each once
for m in $keys; do
  [ -n "$(ls -A "$ARCHIVE" 2>/dev/null)" ] && $G archive "$ARCHIVE" "$(sweep_of $m)" --restore
done
# the first unfinished seed of each method given, not picked yet (a key given twice: its next two seeds)
todo=()
for m in $METHODS; do
  for s in 0 1 2 3; do
    if [ ! -e "$(sweep_of $m)/$m/seed$s/DONE" ] && [[ " ${todo[*]} " != *" $m:$s "* ]]; then todo+=("$m:$s"); break; fi
  done
done
[ ${#todo[@]} -gt 0 ] || { echo "every seed of $METHODS is finished"; exit 0; }
line="$(date -u +%FT%TZ) start $TAG $(git -C "$SRC" rev-parse --short HEAD) ${todo[*]} |$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2)"
echo "$line" | tee -a "$EXP/wall.log" >> "$WALL"
# one sweep (one driver: the sweep's lock) per method key, over its seeds up to its last todo seed;
# the lower seeds are finished (restored), so it trains exactly the todo seeds of that key
pids=()
for m in $keys; do
  top=0
  for ms in "${todo[@]}"; do [ "${ms%%:*}" = "$m" ] && [ $((${ms##*:} + 1)) -gt $top ] && top=$((${ms##*:} + 1)); done
  [ $top -gt 0 ] || continue
  jobs=$(printf '%s\n' "${todo[@]}" | grep -c "^$m:")
  $G sweep $PRESET --methods $m --seeds $top --out "$(sweep_of $m)" --backend local --jobs $jobs > "$EXP/sweep-$m.out" 2>&1 &
  pids+=($!)
done
archived=""
while :; do  # archive each run as it finishes
  alive=0
  for p in "${pids[@]}"; do kill -0 $p 2>/dev/null && alive=1; done
  for ms in "${todo[@]}"; do
    m=${ms%%:*}; s=${ms##*:}
    if [ -e "$(sweep_of $m)/$m/seed$s/DONE" ] && [[ " $archived " != *" $ms "* ]]; then
      $G archive "$(sweep_of $m)" "$ARCHIVE" && archived="$archived $ms" && \
        echo "$(date -u +%FT%TZ) end $m seed$s" | tee -a "$EXP/wall.log" >> "$WALL"
    fi
  done
  [ $alive = 1 ] || break
  sleep 60
done
rc=0
for p in "${pids[@]}"; do wait $p || rc=$?; done
echo "$(date -u +%FT%TZ) sweep exit $rc" | tee -a "$EXP/wall.log" >> "$WALL"
