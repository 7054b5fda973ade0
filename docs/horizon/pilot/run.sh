#!/usr/bin/env bash
# Horizon pilot (issue 34, part 3): CountBased seed 0 on Explore3D-v1 at 200 and at 1000 SAC updates
# per epoch, side by side (one run each, one torch thread each), from the frozen checkout of tag
# horizon-v1 (687edab). Re-running resumes both. Each stretch's start and end go to wall.log.
set -u
cd "${HORIZON_DIR:-/work/exp/horizon}"  # copy of /work/exp/horizon/run.sh, kept in the repository
SRC=/work/exp/horizon-v1src
G=$SRC/.venv/bin/grimgep
echo "$(date -u +%FT%TZ) start $(git -C $SRC rev-parse --short HEAD) $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2)" >> wall.log
for u in 200 1000; do
  $G sweep horizon-pilot-$u --methods countbased-a1 --seeds 1 --out pilot-$u --backend local --jobs 1 > pilot-$u.out 2>&1 &
done
wait
echo "$(date -u +%FT%TZ) end" >> wall.log
