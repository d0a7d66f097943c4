#!/usr/bin/env bash
# Issue 11's GPU figures of the fast path in one device call, each against an earlier commit (BASE_COMMIT,
# default 6f170c6, unpacked in .baseline/ by `git archive $BASE_COMMIT | tar -x -C .baseline`, carried) on the
# same card, after
# ../shared/gpu/stage.sh assembled Warp and usd-core in $HOME/site. Everything lands in $OUT/fastpath.tgz.
#   BUDGET=seconds  STEPS="order airsweep gather profile3d pytest pytest_new waits variant floor check2d vsbase vb_scenes vb_sweep block profile flips scenes catwalk fast robust vgs check3d ogc sweep regress scaling sweep256 pytestall catwalk_def remesh3d garments check checkcost chebyshev"  CW_FRAMES=frames
set -u
cd "$(dirname "$0")/.."
# carry .baseline (and .variant) on every call that runs a step using them: a path not carried is removed on the
# machine (session 10's later calls found no .baseline/benchmarks/); the installed $HOME/base stays while the machine is warm
# the tree travels without .git: `git rev-parse --short HEAD > .gpu/COMMIT` here, carried, names the commit
[[ -f .gpu/COMMIT ]] && export AIRMESH_COMMIT=$(cat .gpu/COMMIT)
site=$HOME/site base=$HOME/base
NEW="env PYTHONSAFEPATH=1 PYTHONPATH=$site"
OLD="env AIRMESH_COMMIT=${BASE_COMMIT:-6f170c6} PYTHONSAFEPATH=1 PYTHONPATH=$base:$site"
VAR="env AIRMESH_COMMIT=${VARIANT_COMMIT:-variant} PYTHONSAFEPATH=1 PYTHONPATH=$HOME/variant:$site"
if [[ -d .variant && ! -d $HOME/variant ]]; then  # a candidate change (git archive of its branch), measured against this tree
  python3 -m pip install -q --no-index --no-deps --no-build-isolation --no-compile --target "$HOME/variant" ./.variant >/dev/null 2>&1 || echo "variant not installed"
fi
if [[ -d .baseline && ! -d $base ]]; then
  python3 -m pip install -q --no-index --no-deps --no-build-isolation --no-compile --target "$base" ./.baseline >/dev/null 2>&1 || echo "baseline not installed"
fi
mkdir -p "$OUT/r"
end=$((SECONDS + ${BUDGET:-560}))
LOGDIR=$OUT/r
. benchmarks/gpu_step.sh
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/r/gpu.txt"
F=${CW_FRAMES:-10}
CW="--device cuda:0 --catwalk --frames $F --set air_passes=8"
for s in ${STEPS:-pytest scenes catwalk vgs check}; do case $s in
  pytest_new) step pytest_new ${CAP_PYTEST_NEW:-150} $NEW python3 -m pytest -q -p no:cacheprovider -k "cuda and not cpu" tests/test_remesh3d.py tests/test_3d_scenes.py tests/test_segment_checker.py tests/test_block_solver.py tests/test_device_flips.py tests/test_transfer.py tests/test_waits.py tests/test_batch_remesh3d.py tests/test_jacobi_gather.py tests/test_checks3d.py tests/test_intersections3d.py ;;
  waits)  # reads and uploads a frame and ms/frame per scene, this tree against the baseline, alternated
    step waits ${CAP_WAITS:-300} $NEW python3 benchmarks/bench_waits.py --device cuda:0 --ref-path $base --frames 40 --rounds ${WAITS_ROUNDS:-2} ${WAITS_SCENES:+--scenes $WAITS_SCENES} --out "$OUT/r/waits.json" ;;
  pytest) step pytest 70 $NEW python3 -m pytest -q -p no:cacheprovider -k cuda tests/test_formulas.py tests/test_solver.py tests/test_3d_constraint.py tests/test_remesh.py tests/test_device_flips.py ;;
  scenes)
    S=stack_compress_2d,pile_2d,box_rotate_2d,mixer_2d
    step scenes_new 80 $NEW python3 benchmarks/bench_scenes.py --device cuda:0 --scenes $S --out "$OUT/r/scenes_new.json"
    step scenes_old 80 $OLD python3 .baseline/benchmarks/bench_scenes.py --device cuda:0 --scenes $S --out "$OUT/r/scenes_old.json" ;;
  flips)  # the 2D scenes with the flips on the device (remesh_on=auto on CUDA) against the host remesher, alternated
    S=stack_compress_2d,pile_2d,box_rotate_2d,mixer_2d
    for r in 1 2; do
      step flips_host_$r 80 $NEW python3 benchmarks/bench_scenes.py --device cuda:0 --frames ${FLIP_FRAMES:-60} --scenes $S --set remesh_on=host --out "$OUT/r/flips_host_$r.json"
      step flips_device_$r 80 $NEW python3 benchmarks/bench_scenes.py --device cuda:0 --frames ${FLIP_FRAMES:-60} --scenes $S --out "$OUT/r/flips_device_$r.json"
    done ;;
  catwalk)
    step catwalk_new ${CAP_CW:-150} $NEW python3 benchmarks/bench_3d.py $CW --variants gs:8x4,jacobi:16x8 --out "$OUT/r/catwalk_new.json"
    step catwalk_old ${CAP_CW:-100} $OLD python3 .baseline/benchmarks/bench_3d.py $CW --variants gs:8x4 --out "$OUT/r/catwalk_old.json" ;;
  fast)  # speed only (no check), new against old in one call, twice
    for r in $(seq ${FAST_REPS:-2}); do
      step cw_old_$r 90 $OLD python3 .baseline/benchmarks/bench_3d.py $CW --no-check --variants gs:8x4,jacobi:16x8 --out "$OUT/r/cw_old_$r.json"
      step cw_new_$r 90 $NEW python3 benchmarks/bench_3d.py $CW --no-check --variants gs:8x4,jacobi:16x8 --out "$OUT/r/cw_new_$r.json"
    done
    step cw_det 90 $NEW python3 benchmarks/bench_3d.py $CW --no-check --set deterministic=true --variants jacobi:16x8 --out "$OUT/r/cw_det.json" ;;
  chebyshev)  # session 15: does Chebyshev (rho 0.95, S 2) keep the cheap jacobi 8x8+4 clean over 120 Cat Walk frames, where plain failed (session 4)?
    step chebyshev ${CAP_CHEBYSHEV:-300} $NEW python3 benchmarks/bench_3d.py --device cuda:0 --catwalk --frames ${CW_FRAMES:-120} \
      --variants jacobi:8x8+4,jacobi:8x8+4:chebyshev_rho=0.95:chebyshev_start=2,jacobi:16x8+8 --out "$OUT/r/chebyshev.json" ;;
  ogc) step ogc50 ${CAP_OGC:-150} $NEW python3 benchmarks/bench_3d.py --device cuda:0 --scenes layers_drop_3d --set layers=50 --set resolution=70 --frames ${OGC_FRAMES:-20} --variants ${OGC_VARIANTS:-gs:8x8,jacobi:16x8} --out "$OUT/r/ogc50.json" ;;
  sweep)
    step sweep_new 90 $NEW python3 benchmarks/bench_sweep.py --device cuda:0 --points ${SWEEP_POINTS:-64} --jobs 0 --out "$OUT/r/sweep_new.json"
    step sweep_old 90 $OLD python3 .baseline/benchmarks/bench_sweep.py --device cuda:0 --points ${SWEEP_POINTS:-64} --jobs 0 --out "$OUT/r/sweep_old.json" ;;
  vgs) step catwalk_vgs ${CAP_CW:-120} $NEW python3 benchmarks/bench_3d.py $CW --set relaxation=2.0 --variants vgs:8x4,vgs:16x8 --out "$OUT/r/catwalk_vgs.json" ;;
  robust) step catwalk_120 ${CAP_ROBUST:-200} $NEW python3 benchmarks/bench_3d.py --device cuda:0 --catwalk --frames 120 --set air_passes=8 --variants ${ROBUST_VARIANTS:-jacobi:16x8,gs:8x4} --out "$OUT/r/catwalk_120.json" ;;
  check3d) step check3d 90 $NEW python3 benchmarks/bench_check3d.py --catwalk --device cuda:0 --out "$OUT/r/bench_check3d.json" ;;
  checkcost)  # a checked frame's launches, copies, reads, syncs and ms (exact check, metrics) against the baseline, alternated;
    # the baseline needs replicas.record_checks (BASE_COMMIT=767c201, the tree before session 14's checkcost, or later)
    step checkcost ${CAP_CHECKCOST:-240} $NEW python3 benchmarks/count_check_work.py --device cuda:0 --ref-path $base \
      --cases ${CHECKCOST_CASES:-layers_drop_3d,catwalk} --frames 4 --rounds 2 --out "$OUT/r/count_check_work.json" ;;
  regress)  # the 3D regression against 6f170c6: adaptive off, with the air friction pass (default) and without
    for af in 0.1 0; do
      step rg_old_$af 100 $OLD python3 .baseline/benchmarks/bench_3d.py $CW --no-check --set air_friction=$af --variants gs:8x4 --out "$OUT/r/rg_old_$af.json"
      step rg_new_$af 90 $NEW python3 benchmarks/bench_3d.py $CW --no-check --set adaptive_substeps=false --set air_friction=$af --variants gs:8x4 --out "$OUT/r/rg_new_$af.json"
    done ;;
  scaling) step scaling_3d ${CAP_SCALING:-200} $NEW python3 -m airmesh_warp bench scaling_3d --device cuda:0 --out "$OUT/r" ;;
  sweep256) step sweep256 ${CAP_SWEEP:-200} $NEW python3 benchmarks/bench_sweep.py --device cuda:0 --points 256 --jobs 0 --out "$OUT/r/sweep256.json" ;;
  pytestall) step pytest_all ${CAP_PYTEST:-240} $NEW python3 -m pytest -q -p no:cacheprovider -k cuda tests/ ;;
  catwalk_def)  # the defaults (gs 8x8+4, exact check every frame): contact_mass_ratio 10 (issue 12's default), and exact masses
    step catwalk_def ${CAP_CW:-150} $NEW python3 benchmarks/bench_3d.py --device cuda:0 --catwalk --frames ${CW_FRAMES:-30} --variants gs --out "$OUT/r/catwalk_def.json"
    step catwalk_def0 ${CAP_CW:-150} $NEW python3 benchmarks/bench_3d.py --device cuda:0 --catwalk --frames ${CW_FRAMES:-30} --set contact_mass_ratio=0 --variants gs --out "$OUT/r/catwalk_def0.json" ;;
  remesh3d) step remesh3d 150 $NEW python3 benchmarks/bench_remesh3d.py --device cuda:0 --out "$OUT/r/remesh3d.json" ;;
  garments) step garments 200 $NEW python3 benchmarks/bench_garments.py --device cuda:0 --sizes default --frames 60; cp benchmarks/results/garments*.json "$OUT/r/" 2>/dev/null ;;
  block)  # the 2D gs substeps as one block launch against a launch per color (gs_launch), alternated, on the same card
    S=stack_compress_2d,pile_2d,box_rotate_2d,mixer_2d
    for r in 1 2; do
      for m in colors block; do
        step scenes_${m}_$r 80 $NEW python3 benchmarks/bench_scenes.py --device cuda:0 --frames ${BLOCK_FRAMES:-60} --scenes $S --set gs_launch=$m --out "$OUT/r/scenes_${m}_$r.json"
      done
    done
    step block_pytest 90 $NEW python3 -m pytest -q -p no:cacheprovider -k cuda tests/test_block_solver.py tests/test_device_flips.py
    for m in colors block; do
      step sweep_$m 100 $NEW python3 benchmarks/bench_sweep.py --device cuda:0 --points ${SWEEP_POINTS:-64} --jobs 0 --gs-launch $m --out "$OUT/r/sweep_$m.json"
    done
    step block_sizes ${CAP_SIZES:-150} $NEW python3 benchmarks/bench_block.py --device cuda:0 --frames 30 --reps 1 --bodies ${BLOCK_BODIES:-20,80,320,1280} --out "$OUT/r/block_sizes.json" ;;
  vsbase|vb_scenes|vb_sweep)  # this commit against BASE_COMMIT on the same card: the 2D scenes at their defaults and the sweep, alternated
    S=stack_compress_2d,pile_2d,box_rotate_2d,mixer_2d
    [[ $s == vb_sweep ]] || for r in $(seq ${VB_REPS:-2}); do
      step vb_scenes_old_$r 80 $OLD python3 .baseline/benchmarks/bench_scenes.py --device cuda:0 --frames 60 --scenes $S --out "$OUT/r/vb_scenes_old_$r.json"
      step vb_scenes_new_$r 80 $NEW python3 benchmarks/bench_scenes.py --device cuda:0 --frames 60 --scenes $S --out "$OUT/r/vb_scenes_new_$r.json"
    done
    [[ $s == vb_scenes ]] || for r in $(seq ${VB_SWEEP_REPS:-1}); do
      step vb_sweep_old_$r 120 $OLD python3 .baseline/benchmarks/bench_sweep.py --device cuda:0 --points ${SWEEP_POINTS:-64} --jobs 0 --out "$OUT/r/vb_sweep_old_$r.json"
      step vb_sweep_new_$r 120 $NEW python3 benchmarks/bench_sweep.py --device cuda:0 --points ${SWEEP_POINTS:-64} --jobs 0 --out "$OUT/r/vb_sweep_new_$r.json"
    done ;;
  variant)  # .variant (VARIANT_COMMIT) against this tree on the same card: its CUDA tests, then the 2D scenes alternated
    step variant_pytest 90 $VAR python3 -m pytest -q -p no:cacheprovider -k cuda .variant/tests/test_transfer.py .variant/tests/test_device_flips.py .variant/tests/test_block_solver.py
    S=stack_compress_2d,pile_2d,box_rotate_2d,mixer_2d
    for r in $(seq ${VAR_REPS:-2}); do
      step var_scenes_this_$r 80 $NEW python3 benchmarks/bench_scenes.py --device cuda:0 --frames 60 --scenes $S --out "$OUT/r/var_scenes_this_$r.json"
      step var_scenes_variant_$r 80 $VAR python3 .variant/benchmarks/bench_scenes.py --device cuda:0 --frames 60 --scenes $S --out "$OUT/r/var_scenes_variant_$r.json"
    done ;;
  floor)  # the quality floor's host work with the device flips (bench_floor.py: its counts, and the 2D hard cases), this tree against BASE_COMMIT (the script runs on either)
    step floor_old 150 $OLD python3 benchmarks/bench_floor.py --device cuda:0 --hard --label old --out "$OUT/r/floor_old.json"
    step floor_new 150 $NEW python3 benchmarks/bench_floor.py --device cuda:0 --hard --label new --out "$OUT/r/floor_new.json" ;;
  check2d) step check2d 90 $NEW python3 benchmarks/bench_check2d.py --device cuda:0 --out "$OUT/r/check2d.json" ;;
  profile)  # where a 2D frame's time goes on the card: cProfile of the host, then the device's activity a frame
    for sc in ${PROFILE_SCENES:-box_rotate_2d stack_compress_2d pile_2d mixer_2d}; do
      step profile_$sc 60 $NEW python3 benchmarks/profile_frame.py $sc --device cuda:0 --frames 60 --top 30 --activity
    done ;;
  order)  # the sweeps' thread order at the Cat Walk size (bench_sweep_order.py): jacobi by lowest particle / by color, gs colors by id / by lowest particle
    step sweep_order ${CAP_ORDER:-240} $NEW python3 benchmarks/bench_sweep_order.py --device cuda:0 --catwalk --frames ${ORDER_FRAMES:-120} --out "$OUT/r/sweep_order.json" ;;
  gather)  # jacobi 16x8+8 at the Cat Walk size, the air swept as a gather (jacobi_gather) against the atomic scatter, and
    # both with deterministic=true (its stored path against the gather for the air), alternated, with the exact check every frame
    step gather_pytest 90 $NEW python3 -m pytest -q -p no:cacheprovider -k cuda tests/test_jacobi_gather.py  # two CUDA runs bit-identical
    GF=${GATHER_FRAMES:-30}
    for r in $(seq ${GATHER_REPS:-1}); do
      for det in false true; do
        for g in false true; do
          step gather_det${det}_g${g}_$r ${CAP_GATHER:-150} $NEW python3 benchmarks/bench_3d.py --device cuda:0 --catwalk --frames $GF --set air_passes=8 \
            --set deterministic=$det --set jacobi_gather=$g --variants jacobi:16x8 --out "$OUT/r/gather_det${det}_g${g}_$r.json"
        done
      done
    done
    step gather_sweep ${CAP_AIRSWEEP:-150} $NEW python3 benchmarks/bench_air_sweep.py --device cuda:0 --catwalk --frames ${AIRSWEEP_FRAMES:-60} --out "$OUT/r/air_sweep_gather.json" ;;
  airsweep)  # one Jacobi air sweep at a Cat Walk contact state against kernels leaving out its parts (bench_air_sweep.py)
    step air_sweep ${CAP_AIRSWEEP:-150} $NEW python3 benchmarks/bench_air_sweep.py --device cuda:0 --catwalk --frames ${AIRSWEEP_FRAMES:-60} --out "$OUT/r/air_sweep.json" ;;
  profile3d)  # where a Cat Walk frame's time goes on the card (jacobi 16x8+8, as session 10's profile)
    step profile_catwalk ${CAP_PROFILE:-150} $NEW python3 benchmarks/profile_frame.py layers_drop_3d --device cuda:0 --frames 10 --top 25 --activity \
      --set layers=28 --set resolution=44 --set air_passes=8 --set solver=${PROFILE_SOLVER:-jacobi} --set iterations=16 --set substeps=8 ;;
  check) step cuda_check 100 $NEW python3 benchmarks/cuda_check.py --device cuda:0 --out "$OUT/r/cuda_check.json" ;;
esac; done
tar czf "$OUT/fastpath.tgz" -C "$OUT" r && rm -rf "$OUT/r"
echo done
