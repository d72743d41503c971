#!/usr/bin/env bash
# Fills benchmarks/gpu/carry/ (git-ignored) with what the GPU run carries to the device
# machine: the wheels of wheels.txt for CPython 3.12 manylinux x86_64 and copies of the two
# pose files of ../shared (the training pool and the held-out poses; ../shared does not
# travel). Prints the sizes; fails if the carry folder passes 16 MiB.
set -euo pipefail
cd "$(dirname "$0")/../.."
carry=benchmarks/gpu/carry
mkdir -p "$carry/wheels" "$carry/poses"
python3 -m pip download --quiet --no-deps --only-binary=:all: --python-version 3.12 \
    --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 \
    --platform manylinux2014_x86_64 -d "$carry/wheels" -r benchmarks/gpu/wheels.txt
cp ../shared/data/poses/dsr_val_2022-04.json ../shared/data/poses/dsr_val.json "$carry/poses/"
ls -l "$carry/wheels" "$carry/poses" | awk 'NF > 5 {printf "%10d  %s\n", $5, $NF}'
total=$(du -sb "$carry" | cut -f1)
tree=$(git ls-files -z | xargs -0 du -cb 2>/dev/null | tail -1 | cut -f1)
echo "carry: $total bytes; tracked tree: $tree bytes; together $(( (total + tree) / 1048576 )) MiB of the device tool's 64"
if [ "$total" -gt $((16 * 1048576)) ]; then echo "prepare.sh: $carry is over 16 MiB" >&2; exit 1; fi
