#!/usr/bin/env bash
# Horizon pilot: every 60 s, the CPU seconds (user + system) of each pilot run's process tree and the
# epochs in its metrics.csv, appended to cpu.log, so the pilot is plotted over CPU-hours whatever else
# shares the cores. Columns: utc, run, epochs_logged, cpu_s (clock ticks / CLK_TCK).
set -u
cd "${HORIZON_DIR:-/work/exp/horizon}"
TCK=$(getconf CLK_TCK)
tree_ticks() {  # utime+stime (+ those of exited, waited-for children) over a pid and its live descendants
  local total=0 p
  for p in $(pstree -pT "$1" 2>/dev/null | grep -o '([0-9]\+)' | tr -d '()'); do
    [ -r /proc/$p/stat ] || continue
    total=$(( total + $(awk '{print $14 + $15 + $16 + $17}' /proc/$p/stat 2>/dev/null || echo 0) ))
  done
  echo $total
}
while pgrep -f "grimgep sweep horizon-pilot" >/dev/null; do
  for u in 200 1000; do
    pid=$(pgrep -f "grimgep sweep horizon-pilot-$u " | head -1)
    [ -n "$pid" ] || continue
    m=$(find pilot-$u -name metrics.csv 2>/dev/null | head -1)
    n=0; [ -n "$m" ] && n=$(( $(wc -l < "$m") - 1 ))
    echo "$(date -u +%FT%TZ) $u $n $(( $(tree_ticks $pid) / TCK ))" >> cpu.log
  done
  sleep 60
done
