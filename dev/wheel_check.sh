#!/usr/bin/env bash
# The wheel, as a new user gets it: built from the checkout's sources, installed into a new
# virtual environment (the CPU build of torch first, then the wheel with its dependencies), then
# `grimgep --version` and `grimgep train tiny` run from a folder outside the checkout, so the
# installed package runs, not the source tree. Passes when the version printed is pyproject's,
# the package imports from the new environment with every file of src/grimgep (package data
# too), the wheel carries LICENSE, and the run folder holds a metrics.csv of 2 epochs and DONE.
#
#   bash dev/wheel_check.sh                  # everything in a temporary folder, removed after
#   KEEP=1 bash dev/wheel_check.sh           # keep it (its path is printed)
#
# PYTHON: the interpreter of the new environment (default python3; torch 2.13.0's CPU wheel is
# for CPython 3.11). TORCH: the torch requirement installed first (default torch==2.13.0: an
# unpinned torch would pull a multi-GB CUDA build). EXTRAS: extras of the wheel, e.g. "[plots]"
# (default none: `train tiny` on the default PlaygroundRGB env needs only the core).
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
PYTHON=${PYTHON:-python3}
TORCH=${TORCH:-torch==2.13.0}
EXTRAS=${EXTRAS:-}
WORK=$(mktemp -d "${TMPDIR:-/tmp}/grimgep-wheel.XXXXXX")
if [ "${KEEP:-0}" = 1 ]; then
    echo "wheel check: keeping $WORK"
else
    trap 'rm -rf "$WORK"' EXIT
fi
export PIP_DISABLE_PIP_VERSION_CHECK=1 PYTHONUNBUFFERED=1
t0=$(date +%s)
lap() { local now; now=$(date +%s); echo "  ($(( now - t0 )) s so far)"; }
fail() { echo "wheel check: FAILED: $*" >&2; exit 1; }
# pip, its stderr shown only when it fails (a local index's warnings otherwise flood the log)
pip_() { "$VENV/pip" "$@" 2>"$WORK/pip.err" || { cat "$WORK/pip.err" >&2; fail "pip $*"; }; }

# The distribution's files only, copied out of the checkout: the build writes its build/ and
# *.egg-info/ there and never into the checkout, and a file the build needs but this list lacks fails here.
echo "== sources"
mkdir "$WORK/src"
tar -C "$ROOT" --exclude=__pycache__ --exclude='*.egg-info' -cf - pyproject.toml README.md LICENSE src |
    tar -C "$WORK/src" -xf -
want=$("$PYTHON" -c 'import sys, tomllib; print(tomllib.load(open(sys.argv[1], "rb"))["project"]["version"])' \
    "$ROOT/pyproject.toml")

echo "== new environment ($("$PYTHON" --version))"
"$PYTHON" -m venv "$WORK/venv"
VENV="$WORK/venv/bin"
lap

echo "== wheel"
pip_ wheel -q --no-deps -w "$WORK/dist" "$WORK/src"
WHEEL=$(ls "$WORK"/dist/grimgep-*.whl)
echo "  $(basename "$WHEEL")"
lap

echo "== $TORCH, then the wheel$EXTRAS"
pip_ install -q "$TORCH"
pip_ install -q "$WHEEL$EXTRAS"
lap

echo "== from outside the checkout ($WORK/elsewhere)"
mkdir "$WORK/elsewhere"
cd "$WORK/elsewhere"
got=$("$VENV/grimgep" --version) || fail "grimgep --version exited non-zero"
echo "  grimgep --version: $got"
[ "$got" = "grimgep $want" ] || fail "grimgep --version printed '$got', expected 'grimgep $want'"
[ "$("$VENV/grimgep" -V)" = "$got" ] || fail "grimgep -V differs from --version"
where=$("$VENV/python" -c 'import grimgep; print(grimgep.__file__)')
echo "  imports $where"
case "$where" in "$WORK/venv/"*) ;; *) fail "grimgep imported from $where, not the new environment" ;; esac
"$VENV/python" - "$WORK/src/src/grimgep" <<'EOF' || fail "the wheel lacks files of the source package"
import importlib.util
import pathlib
import sys

src = pathlib.Path(sys.argv[1])
installed = pathlib.Path(importlib.util.find_spec("grimgep").origin).parent
files = [p.relative_to(src) for p in src.rglob("*") if p.is_file()]
missing = [str(f) for f in files if not (installed / f).is_file()]
assert not missing, f"not installed: {missing}"
print(f"  all {len(files)} files of src/grimgep installed ({sum(f.suffix != '.py' for f in files)} of them data)")
EOF
"$VENV/python" - <<'EOF' || fail "the installed distribution carries no LICENSE"
from importlib.metadata import distribution

dist = distribution("grimgep")
files = [str(f) for f in dist.files if f.name == "LICENSE"]
assert files and "MIT License" in (dist.locate_file(files[0]).read_text()), files
assert dist.metadata["License-Expression"] == "MIT", dist.metadata["License-Expression"]
print(f"  license: {dist.metadata['License-Expression']}, {files[0]}")
EOF

echo "== grimgep train tiny"
"$VENV/grimgep" train tiny --run-dir "$WORK/run"
"$VENV/python" - "$WORK/run" <<'EOF' || fail "the run folder is not a finished 2-epoch run"
import csv
import pathlib
import sys

run = pathlib.Path(sys.argv[1])
rows = list(csv.DictReader((run / "metrics.csv").open()))
assert [r["epoch"] for r in rows] == ["1", "2"], [r["epoch"] for r in rows]
assert (run / "DONE").exists() and (run / "checkpoint.pt").exists() and (run / "config.json").exists()
print(f"  {run}: metrics.csv epochs {', '.join(r['epoch'] for r in rows)}; config.json, checkpoint.pt, DONE")
EOF
echo "wheel check: passed in $(( $(date +%s) - t0 )) s"
