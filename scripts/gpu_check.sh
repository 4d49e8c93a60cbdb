#!/usr/bin/env bash
# The GPU checks in one run of about ten minutes, on any machine with a CUDA GPU:
#   1. the card, the driver and torch's view of them;
#   2. the GPU test tier (tests/train/test_cuda.py: CUDA training in fp32, bf16 and fp16,
#      inference on the GPU against the CPU, MuJoCo rendering through the GPU's EGL);
#   3. `bench sim`, `bench train` and `bench rollout` (rendering and training on the GPU);
#   4. from those rates, how long the `paper` profile's loop would take here (`bench estimate`);
#   5. as much of the `paper` profile's loop as fits in the time left.
# Results go to OUT (default runs/gpu-check): one file per step and summary.json.
#
#   scripts/gpu_check.sh [OUT]          BUDGET_S=600 PYTHON=.venv/bin/python by default
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/gpu-check}
BUDGET_S=${BUDGET_S:-600}
PY=${PYTHON:-.venv/bin/python}
[ -x "$PY" ] || PY=python3
mkdir -p "$OUT"
export MUJOCO_GL=${MUJOCO_GL:-egl} PYOPENGL_PLATFORM=${PYOPENGL_PLATFORM:-egl} PYTHONUNBUFFERED=1
start=$(date +%s)
failed=()

left() { echo $(( BUDGET_S - ($(date +%s) - start) )); }

# step NAME LIMIT_S CMD...: run CMD with stdout to OUT/NAME.json (or .txt), stderr to OUT/NAME.log
step() {
  local name=$1 limit=$2; shift 2
  local t0 rc
  t0=$(date +%s)
  [ "$limit" -gt "$(left)" ] && limit=$(left)
  if [ "$limit" -le 0 ]; then echo "== $name: no time left"; failed+=("$name"); return; fi
  echo "== $name (at most ${limit} s)"
  timeout "$limit" "$@" >"$OUT/$name.out" 2>"$OUT/$name.log"
  rc=$?
  echo "   exit $rc after $(( $(date +%s) - t0 )) s"
  tail -n 3 "$OUT/$name.out"
  [ "$rc" -eq 0 ] || failed+=("$name")
}

if ! "$PY" -c 'import torch, sys; sys.exit(0 if torch.cuda.is_available() else 1)'; then
  echo "gpu_check: torch ($PY) sees no CUDA device; nothing to check here" >&2
  exit 2
fi
step device 30 sh -c "nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv; \
  $PY -c 'import torch; print(torch.__version__, torch.version.cuda, torch.cuda.get_device_name(0))'"
step gpu_tests 180 "$PY" -m pytest -q -p no:cacheprovider -rs tests/train/test_cuda.py
step bench_sim 60 "$PY" -m orchardnav bench sim --json
step bench_train 120 "$PY" -m orchardnav bench train --json --device cuda --vae-batch 128 --vae-steps 20
step bench_rollout 90 "$PY" -m orchardnav bench rollout --json --workers "$(nproc)"
step estimate 30 "$PY" -m orchardnav bench estimate --json --profile paper \
  --train "$OUT/bench_train.out" --rollout "$OUT/bench_rollout.out"
step paper_loop "$(left)" "$PY" -m orchardnav dagger --workdir "$OUT/paper" --profile paper

"$PY" - "$OUT" "${failed[@]}" <<'EOF'
import json, sys
from pathlib import Path
out, failed = Path(sys.argv[1]), sys.argv[2:]
summary = {"failed": failed}
for name in ("bench_sim", "bench_train", "bench_rollout", "estimate"):
    try:
        summary[name] = json.loads((out / f"{name}.out").read_text().strip().splitlines()[-1])
    except (OSError, ValueError, IndexError):
        summary[name] = None
paper = out / "paper"
summary["paper_loop_finished"] = sorted(p.parent.name for p in paper.glob("iter_*/metrics.json"))
(out / "summary.json").write_text(json.dumps(summary, indent=1))
print(json.dumps(summary, indent=1))
EOF
echo "gpu_check: $(( $(date +%s) - start )) s; failed: ${failed[*]:-none}"
[ ${#failed[@]} -eq 0 ] || [ "${failed[*]}" = "paper_loop" ]
