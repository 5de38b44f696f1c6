#!/usr/bin/env bash
# The first run on a GPU machine, every figure into one file, in at most about 5 minutes:
# tests/test_cuda.py (with the stacked twin critics against two separate networks, and the
# Graph-SAC update on the GPU against the CPU's), `python -m bench.device` (GPU against CPU:
# the Graph-SAC update there is the one with the twins in one pass; with the captured MLP
# update) and a tiny co-adaptation run on the GPU.
#
#   bench/gpu_check.sh [--device cuda|cuda:N|cpu] [--out gpu-check.txt]
#
# --device cpu is the dry run of a machine without a GPU: the CUDA tests skip themselves, and
# the benchmark and the run are made small, so that it checks the script in a few minutes.
# Python: $PYTHON, else .venv/bin/python, else python3; it must import sgmorph (and, for a
# GPU, a CUDA build of torch). Each step has its own time limit; a step that fails or runs
# out of time is recorded as such and the next one runs. The file is written as
# OUT.part while the steps run and renamed to OUT at the end; exit status 1 if a step failed.
set -u -o pipefail

device=cuda
out=gpu-check.txt
while [ $# -gt 0 ]; do
  case "$1" in
    --device|--out)
      if [ $# -lt 2 ]; then echo "error: bench/gpu_check.sh: $1 needs a value" >&2; exit 1; fi
      if [ "$1" = --device ]; then device=$2; else out=$2; fi
      shift 2 ;;
    *) echo "error: bench/gpu_check.sh: unknown argument $1 (it takes --device and --out)" >&2; exit 1 ;;
  esac
done
cd "$(dirname "$0")/.." || exit 1
if [ -n "${PYTHON:-}" ]; then py=$PYTHON
elif [ -x .venv/bin/python ]; then py=.venv/bin/python
else py=python3
fi
if ! "$py" -c "import sgmorph, torch" 2>/dev/null; then
  echo "error: bench/gpu_check.sh: $py cannot import sgmorph and torch (set PYTHON)" >&2; exit 1
fi
case "$device" in
  cpu) bench_args=(--runs 1 --cpu-mlp-iters 20 --cpu-gnn-iters 2 --buckets 14 --fill-steps 100 --warmup 200)
       limits=(120 300 240) ;;
  cuda|cuda:[0-9]*) bench_args=(--runs 3 --capture)
       limits=(90 170 40) ;;
  *) echo "error: bench/gpu_check.sh: --device must be cuda, cuda:N or cpu, not $device" >&2; exit 1 ;;
esac

part="$out.part"
runs=$(mktemp -d)
trap 'rm -rf "$runs"' EXIT
export PYTHONUNBUFFERED=1
failed=0

# step TITLE LIMIT COMMAND...: the command's output into the file, with its status and seconds
step() {
  local title=$1 limit=$2 start=$SECONDS status
  shift 2
  echo "== $title (limit ${limit}s): $*" >>"$part"
  timeout --kill-after=10 "$limit" "$@" >>"$part" 2>&1
  status=$?
  # pytest's 5 (no test ran) is the CPU dry run's test_cuda.py, which skips itself without a GPU
  if [ "$status" -ne 0 ] && ! { [ "$status" -eq 5 ] && [ "$device" = cpu ]; }; then failed=1; fi
  case "$status" in 124|137) status="$status (out of time)" ;; esac
  echo "== $title: exit $status after $((SECONDS - start)) s" >>"$part"
  echo >>"$part"
}

{
  echo "bench/gpu_check.sh --device $device, $(date -u '+%Y-%m-%d %H:%M:%S UTC')"
  echo "host: $(uname -n), $(nproc) CPUs, commit $(git rev-parse --short HEAD 2>/dev/null || echo unknown)"
  command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
  "$py" -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda,
    [torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count())] if torch.cuda.is_available() else 'no CUDA device')"
  echo
} >"$part" 2>&1

step "tests/test_cuda.py" "${limits[0]}" "$py" -m pytest -q -rA --tb=short -p no:cacheprovider tests/test_cuda.py
step "python -m bench.device" "${limits[1]}" "$py" -m bench.device --device "$device" "${bench_args[@]}"
step "tiny coadapt (8 episodes of 100 steps, 50 MLP + 5 Graph-SAC updates each)" "${limits[2]}" "$py" -c "
import sys
from sgmorph_cli.app import main
sys.argv = ['sgmorph', 'coadapt', '--env', 'halfcheetah', '--method', 'sgmorph', '--scale', 'tiny', '--graphs', '2',
            '--initial-episodes', '1', '--episodes-per-design', '2', '--cycles', '2', '--max-steps', '100',
            '--set', 'sac.train_iters=50', '--set', 'graph_sac.iters_per_episode=5', '--device', sys.argv[1],
            '--runs', sys.argv[2]]
main()
" "$device" "$runs"
run_file=$(find "$runs" -name coadapt.json | head -n 1)
if [ -n "$run_file" ]; then
  "$py" -c "
import json, sys
run = json.load(open(sys.argv[1]))
print('tiny coadapt:', json.dumps({k: run.get(k) for k in ('devices', 'designs_built', 'planned_cycles', 'precision')}))
" "$run_file" >>"$part" 2>&1
fi
mv "$part" "$out"
echo "bench/gpu_check.sh: figures in $out$([ $failed -eq 1 ] && echo '; a step failed')" >&2
exit $failed
