#!/usr/bin/env bash
# One device check (under 8 minutes on a GPU): a `paper` epoch of PlaygroundRGB (Skew-Fit) and of
# Explore3D (GRIM-CountBased), split by phase, then the SAC benchmark, on CUDA when torch sees a
# GPU and on the CPU otherwise (the same script, slower: about 12 minutes on a 2-core machine).
#
#   bash benchmarks/gpu_check.sh                 # everything, into stdout
#   EPOCHS=1 SAC_ROUNDS=3 bash benchmarks/gpu_check.sh
#
# PYTHON picks the interpreter (default: .venv/bin/python if present, else python3). The SAC
# benchmark compares with Stable-Baselines3 when it is installed and times grimgep's SAC alone
# otherwise (`--no-sb3`).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-$( [ -x .venv/bin/python ] && echo .venv/bin/python || echo python3 )}
EPOCHS=${EPOCHS:-2}
SAC_ROUNDS=${SAC_ROUNDS:-6}
export PYTHONUNBUFFERED=1 PYGLET_HEADLESS=True
DEVICE=$("$PYTHON" -c 'import torch; print("cuda" if torch.cuda.is_available() else "cpu")')
echo "== device: $DEVICE ($("$PYTHON" -c 'import torch; print(torch.cuda.get_device_name() if torch.cuda.is_available() else "no GPU")'))"
nproc
echo "== paper epoch, PlaygroundRGB, Skew-Fit"
"$PYTHON" benchmarks/bench_epoch.py --preset paper --sampler skewfit --alpha -1 --epochs "$EPOCHS" --device "$DEVICE"
echo "== paper epoch, Explore3D, GRIM-CountBased"
"$PYTHON" benchmarks/bench_epoch.py --preset paper-3d --sampler grim-countbased --alpha -1 --epochs "$EPOCHS" --device "$DEVICE"
echo "== SAC, batch 1024, hidden [400, 300]"
SB3=$("$PYTHON" -c 'import stable_baselines3' 2>/dev/null && echo "" || echo "--no-sb3")
"$PYTHON" benchmarks/bench_sac.py --device "$DEVICE" --rounds "$SAC_ROUNDS" $SB3
