#!/usr/bin/env bash
# Every GPU figure BENCHMARKS.md lacks, in one device call (under 590 s), after ../shared/gpu/stage.sh has
# assembled Warp and usd-core in $HOME/site (two calls before this one: see shared/gpu/README.md).
# Full logs and result files go to $OUT; each step prints its last lines. The GPU machine's Warp has no CPU
# compiler, so the CPU halves (cuda_check's reference) are computed here beforehand and carried.
# pytest needs pure-Python wheels for Python 3.12 unpacked in .gpu/pylib (pytest, pluggy, iniconfig,
# packaging, hypothesis, sortedcontainers, attrs: `pip download --python-version 3.12 --only-binary=:all:`).
#   BUDGET=seconds  STEPS="pytest check scaling scaling_3d catwalk launch scenes b3d sweep"  CAP_<STEP>=seconds
set -u
cd "$(dirname "$0")/.."
export PYTHONSAFEPATH=1 PYTHONPATH=$HOME/site:$PWD/.gpu/pylib
end=$((SECONDS + ${BUDGET:-585}))
LOGDIR=$OUT
. benchmarks/gpu_step.sh
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.max.sm --format=csv | tee "$OUT/gpu.txt"
for s in ${STEPS:-pytest check scaling scaling_3d catwalk launch scenes b3d sweep}; do case $s in
  pytest) step pytest_cuda ${CAP_PYTEST:-60} python3 -m pytest -q -p no:cacheprovider -k cuda tests/test_formulas.py tests/test_solver.py tests/test_remesh.py tests/test_3d_constraint.py ;;
  check) step cuda_check ${CAP_CHECK:-90} python3 benchmarks/cuda_check.py --device cuda:0 --out "$OUT/cuda_check.json" ;;
  scenes) step scenes 80 python3 benchmarks/bench_scenes.py --device cuda:0 --scenes stack_compress_2d,pile_2d,box_rotate_2d,mixer_2d --out "$OUT/scenes_cuda.json" ;;
  launch) step launch ${CAP_LAUNCH:-60} python3 -m airmesh_warp bench launch_overhead --device cuda:0 --out "$OUT" ;;
  catwalk) step catwalk ${CAP_CATWALK:-150} python3 benchmarks/bench_3d.py --device cuda:0 --catwalk --frames ${CW_FRAMES:-15} --variants ${CW_VARIANTS:-gs,jacobi,gs:4x4} --out "$OUT/bench3d_cuda.json" ;;
  scaling_quick) step scaling ${CAP_SCALING:-50} python3 -m airmesh_warp bench scaling --quick --device cuda:0 --out "$OUT" ;;
  scaling) step scaling 170 python3 -m airmesh_warp bench scaling --device cuda:0 --out "$OUT" ;;
  scaling_3d) step scaling_3d ${CAP_SCALING3D:-90} python3 -m airmesh_warp bench scaling_3d --device cuda:0 --out "$OUT" ;;
  b3d) step bench3d 90 python3 benchmarks/bench_3d.py --device cuda:0 --frames 30 --variants gs,jacobi --out "$OUT/bench3d_default_cuda.json" ;;
  sweep) step sweep 60 python3 benchmarks/bench_sweep.py --device cuda:0 --out "$OUT/sweep_cuda.json" ;;
esac; done
echo done
