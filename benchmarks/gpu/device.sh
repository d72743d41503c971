#!/usr/bin/env bash
# The device commands of the GPU run (benchmarks/gpu/README.md), from the repository root:
#   bash benchmarks/gpu/device.sh train [train_960.py options]   (≤ 9 min)
#   bash benchmarks/gpu/device.sh bench [bench_gpu.py options]   (≤ 3 min, right after train)
# Installs the carried wheels into /tmp/site (kalicalib itself runs from the source tree on
# PYTHONPATH: no build, no dependency resolution, the image's torch stays), then runs the
# step with a hard timeout, its log teed to $OUT.
set -uo pipefail
cd "$(dirname "$0")/../.."
: "${OUT:?the device tool sets OUT}"
step=${1:?train or bench}
shift
case "$step" in train|bench) ;; *) echo "device.sh: unknown step '$step' (train or bench)" >&2; exit 2 ;; esac
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target /tmp/site benchmarks/gpu/carry/wheels/*.whl || { echo "device.sh: wheel install failed"; exit 3; }
export PYTHONPATH="$PWD:/tmp/site" PYTHONUNBUFFERED=1 NO_ALBUMENTATIONS_UPDATE=1  # no network there
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
case "$step" in
  train) timeout -k 5 525 python3 benchmarks/gpu/train_960.py --out "$OUT" --work /tmp/gpu_run \
             --budget-s 480 "$@" 2>&1 | tee "$OUT/train_log.txt" ;;
  bench) timeout -k 5 172 python3 benchmarks/gpu/bench_gpu.py --new /tmp/gpu_run/best.pt \
             --out "$OUT" --budget-s 160 "$@" 2>&1 | tee "$OUT/bench_log.txt" ;;
esac
