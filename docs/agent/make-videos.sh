#!/usr/bin/env bash
# The videos of docs/agent.md, made from a run folder:
#   docs/agent/make-videos.sh NAME RUN_DIR [grimgep eval options]
# writes docs/agent/NAME/: one MP4 per episode (grimgep eval --video), the contact sheet and the
# JSON index of the results, and refuses a file of 2 MB or more (the page's limit). For example:
#   docs/agent/make-videos.sh playground-demo runs/demo-onlinerig-seed0 --first 3
#   docs/agent/make-videos.sh explore3d-grim-buffer RUN --goals buffer:4
set -euo pipefail
NAME=${1:?usage: make-videos.sh NAME RUN_DIR [grimgep eval options]}
RUN=${2:?usage: make-videos.sh NAME RUN_DIR [grimgep eval options]}
shift 2
REPO=$(git -C "$(dirname "$0")" rev-parse --show-toplevel)
G=${GRIMGEP:-$REPO/.venv/bin/grimgep}
OUT=$REPO/docs/agent/$NAME
"$G" eval "$RUN" --video --video-formats mp4 --out "$OUT" "$@"
big=$(find "$OUT" -type f -size +1999k)
[ -z "$big" ] || { echo "over 2 MB: $big (fewer steps or --first)"; exit 1; }
du -sh "$OUT"
