#!/usr/bin/env bash
# GPU benchmarks, part 1: MPC, model, simulator and closed-loop benchmarks, then the 46-episode
# dataset and the closed loop (one H100/H200; STEPS picks the steps and their order).
# Run on the GPU machine from the repo root: bash tools/gpu_bench1.sh  (writes under $OUT)
# Wheels the GPU image lacks (osqp clarabel tensorboardX tqdm and the project's pins) go in .whl/.
set -u
export PYTHONUNBUFFERED=1 JSPARTAN_CACHE_DIR=${JSPARTAN_CACHE_DIR:-/tmp/xla} MUJOCO_GL=disable  # the device image has no libEGL
source tools/install_wheels.sh || exit 1
OUT=${OUT:-/tmp/out}; mkdir -p $OUT
DEADLINE=$(( $(date +%s) + ${BUDGET:-570} ))
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee $OUT/gpu.txt
python3 -c "import jax, importlib.util as u; print(jax.__version__, jax.devices()); print({m: bool(u.find_spec(m)) for m in ('sklearn','matplotlib','tqdm','imageio','osqp','tensorboardX')})" 2>&1 | tee -a $OUT/gpu.txt
run() {  # name timeout cmd...: each step gets at most what is left before the deadline
  local name=$1 t=$2; shift 2; local left=$(( DEADLINE - $(date +%s) )); (( t > left )) && t=$left
  (( t < 20 )) && { echo "$name skipped (no time left)"; return; }
  local t0=$(date +%s); timeout $t "$@" > $OUT/$name.json 2> $OUT/$name.err
  echo "$name rc=$? $(( $(date +%s) - t0 ))s"; tail -c 700 $OUT/$name.json; echo
}
CB_FLAGS="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE --xla_gpu_graph_min_graph_size=1"
# Steps run in the order given, e.g. STEPS="mpc generate stats sim" (the default: below).
for step in ${STEPS:-mpc model sim generate stats loop}; do
  case $step in
    mpc) run bench_mpc 150 python3 -m jspartan.cli bench mpc --json ;;
    model) run bench_model 80 python3 -m jspartan.cli bench model --json ;;
    sim) run bench_sim 150 python3 -m jspartan.cli bench sim --json ;;
    generate) JAX_LOG_COMPILES=1 run generate ${GEN_T:-300} python3 -m jspartan.cli generate --task spartan --episodes 46 --users 15 --seed 0 --out ${D46:-/tmp/spartan46} ;;  # progress (simulated s) to generate.err
    # The same on the compiled programs of an earlier generate (JSPARTAN_CACHE_DIR kept): seed 1.
    generate_warm) JAX_LOG_COMPILES=1 run generate_warm ${GEN_T:-300} python3 -m jspartan.cli generate --task spartan --episodes 46 --users 15 --seed 1 --out ${D46:-/tmp/spartan46}_seed1 ;;
    stats) run stats 20 python3 -m jspartan.cli stats ${D46:-/tmp/spartan46} --json ;;
    stats_warm) run stats_warm 20 python3 -m jspartan.cli stats ${D46:-/tmp/spartan46}_seed1 --json ;;
    # The dataset with whichever of loops / unrolled (config sim.solver) gave the faster
    # 46-scene physics step in this run (steps latp, latp_unroll); plain generate uses auto.
    generate_best) sol=$(python3 -c "import json; a, b = (json.load(open('$OUT/bench_' + n + '.json'))['physics_steps_per_s'] for n in ('latp', 'latp_unroll')); print('unrolled' if b > a else 'loops')" 2>/dev/null || echo loops)
      echo "generate_best: sim.solver=$sol"; run generate_$sol 330 python3 -m jspartan.cli generate --task spartan --episodes 46 --users 15 --seed 0 --set sim.solver=$sol --out /tmp/spartan46_$sol ;;
    # Physics alone at the dataset's 46 scenes (latency), loops and unrolled.
    latp) run bench_latp 60 python3 -m jspartan.cli bench sim --solver loops --parts physics --envs 46 --steps 500 --json ;;
    latp_unroll) run bench_latp_unroll 120 python3 -m jspartan.cli bench sim --solver unrolled --parts physics --envs 46 --steps 500 --json ;;
    # latp_scan: physics at 46 envs, masked scans, the asset's caps (4 / 4); then the same with
    # the line search capped at 8 (bench_latp_scan_ls8; same run).
    latp_scan) run bench_latp_scan 90 python3 -m jspartan.cli bench sim --solver scanned --parts physics --envs 46 --steps 500 --json
      run bench_latp_scan_ls8 90 python3 -m jspartan.cli bench sim --solver scanned --parts physics --envs 46 --steps 500 --option ls_iterations=8 --json ;;
    loop) run bench_loop 180 python3 -m jspartan.cli bench loop --episode-s 10 --json ;;
    # The dataset's regime: 46 scenes, latency-bound (physics step and operator tick), with
    # XLA's default command buffers and with while loops captured as CUDA graphs too.
    lat) run bench_lat 120 python3 -m jspartan.cli bench sim --solver loops --parts physics,rollout --envs 46 --steps 500 --rollout-envs 46 --rollout-s 10 --json ;;
    lat_cb) XLA_FLAGS="${XLA_FLAGS:-} $CB_FLAGS" run bench_lat_cb 120 python3 -m jspartan.cli bench sim --parts physics,rollout --envs 46 --steps 500 --rollout-envs 46 --rollout-s 10 --json ;;
    generate_cb) XLA_FLAGS="${XLA_FLAGS:-} $CB_FLAGS" run generate_cb 300 python3 -m jspartan.cli generate --task spartan --episodes 46 --users 15 --seed 0 --out /tmp/spartan46cb ;;
    # MJX's solver loops unrolled (sims.solver_unroll): fewer host syncs and longer CUDA graphs.
    lat_unroll) run bench_lat_unroll 150 python3 -m jspartan.cli bench sim --solver unrolled --parts physics,rollout --envs 46 --steps 500 --rollout-envs 46 --rollout-s 10 --json ;;
    phys_unroll) run bench_phys_unroll 120 python3 -m jspartan.cli bench sim --solver unrolled --parts physics --envs 4096 --steps 200 --json ;;
    # The scene without the vertex spheres (ring segments against the table), for A/B runs:
    # tools/spartan_segment_table.xml.
    phys_old) run bench_phys_old 90 python3 -m jspartan.cli bench sim --parts physics --envs 4096 --steps 200 --scene-xml tools/spartan_segment_table.xml --json ;;
    lat_old) run bench_lat_old 120 python3 -m jspartan.cli bench sim --parts physics,rollout --envs 46 --steps 500 --rollout-envs 46 --rollout-s 10 --scene-xml tools/spartan_segment_table.xml --json ;;
    # Where the dataset's 46-scene tick spends its time: a rollout tick, physics alone, and a
    # profiled trace's kernels per physics step (tools/gpu_profile46.py).
    profile) run profile46 200 python3 tools/gpu_profile46.py ;;
    # opt_N_I_L: physics at N envs with solver caps iterations=I, ls_iterations=L (a sensitivity
    # probe: how much of the step is the solver; the asset's caps are 4 / 4).
    opt_*) IFS=_ read -r _ n i l <<< "$step"; run bench_$step 90 python3 -m jspartan.cli bench sim --parts physics --envs $n --steps 200 --option iterations=$i --option ls_iterations=$l --json ;;
    # physN: the default solver mode (auto: unrolled on a GPU); physloopsN: the loops.
    physloops*) run bench_$step 90 python3 -m jspartan.cli bench sim --solver loops --parts physics --envs ${step#physloops} --steps 200 --json ;;
    phys*) run bench_$step 90 python3 -m jspartan.cli bench sim --parts physics --envs ${step#phys} --steps 200 --json ;;
    *) echo "unknown step $step (mpc model sim generate stats loop profile lat lat_cb lat_unroll phys_unroll phys_old lat_old latp latp_unroll generate_best physN physloopsN generate_cb latp_scan)"; exit 2 ;;
  esac
done
for f in $OUT/*.err; do echo "== $f"; grep -v -i "warp\|warning" $f | tail -n 4; done > $OUT/errors.txt 2>/dev/null
