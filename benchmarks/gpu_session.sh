#!/usr/bin/env bash
# The GPU machine's benchmark session, in stages that each fit one device call (10 min).
#   stage solver: GPU/CPU check, step time, the warm-start tables (needs warp in /tmp/site)
#   stage lab:    the paper's Tables 1–4, server polling, viewer clients (needs the .whl wheels too)
#   stage perf:   step time, the paper's Tables 1–4 + scaling, the 288 k × 5 s runs, feature cost (warp only)
#   stage check:  row-merged cell walk against cell by cell, step time, the 288 k × 5 s pinned and free, kernel profile
#   stage final:  advance() against step(), the 288 k × 5 s runs with and without the pipelined stats
#   stage next:   vec4_kappa and boundary_storage=cells against the default
#   stage experiments: Tables 5–7 (and our filtered rows) through the experiments API, every job from scratch (carry .whl)
#   stage pareto: run time against error on both scenes at the paper's size
#   stage shared: boundary_storage=shared against lists and cells (memory, step, the 288 k runs)
#   stage fused:  CodeGen.fuse_divergence_mask (the default) against the separate mask pass
#   stage last:   the fewest runs that answer the open questions: filtered + clamp on the 288 k dam break, the sphere rows, pinned step and memory
#   stage dam:    filtered's settings from the sphere, and the clamp, on the 288 k dam break, three runs each
#   stage dam2, eject, eject2: more repeats; the same runs with the failure speed out of reach; with max_ejected = 10
#   stage sphere_next: the paper's sphere from freely and from damped settled states, trapped particles taken out, per-step series
#   stage sphere_shell: the same from states with the sphere's particles moved out (shell_offset 0.06 and 0.1 d)
#   stage sphere_keep: the sphere with the new defaults (fluid kept out of it, particles at R − 0.44 d)
#   stage stability: Table 7 and filtered min-iteration rows, the 20 s 288 k run, a kernel profile (warp only)
# Results are packed into $OUT/<stage>.tgz (the device returns at most 8 files).
set -uo pipefail
stage=$1
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
res=/tmp/res-$stage
mkdir -p "$res"
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | tee "$res/card.txt"
quiet() { grep -v -E "^Module |took .* ms"; }
pack() { tar czf "$OUT/$stage.tgz" -C "$res" .; }  # what the stage has so far, in case a later command runs out of time
stem() { echo "$1" | tr -dc 'a-z0-9.'; }            # a file-name stem from a JSON argument
mode_of() { python3 -c "import json,sys; print(json.loads(sys.argv[1])['warm_start'])" "$1"; }
# one whole 288 k dam-break run: $1 result name, $2 warm start, $3 SolverParams JSON, then more whole_run.py arguments;
# prints the one-line outcome (the full record goes to $res/<name>.json)
whole() {
  local name=$1 mode=$2 params=$3; shift 3
  timeout 45 python3 benchmarks/whole_run.py --modes "$mode" --params "$params" --batch 50 "$@" --json "$res/$name.json" 2>&1 \
    | grep -o -E '"status": "[^"]{0,60}|"wall_s_total": [0-9.]*|"ms_step_median": [0-9.]*|"max_speed": [0-9.]*|"density_iterations_mean": [0-9.]*|"lost_last": [0-9]*|"ejected_last": [0-9]*|"energy_max_over_initial": [0-9.]*' \
    | tr '\n' ' '; echo " $mode $params #$name"
}
damrun() { whole "dam_$1_$(stem "$2")_$3" "$1" "$2"; }  # $1 warm start, $2 params, $3 repeat
# warmstart.py's rows, one line per settled state: its preparation, then each row's warm start, step time, std and mean F_y
rowsum() {
  grep --line-buffered -o -E 'settled.*|"warm_start": "[a-z]*"|"filter_blend": [0-9.]*|"warm_start_clamp": [0-9.]*|"ms_per_step": [0-9.]{5}|"fy_std_over_buoyancy": [0-9.]{6}|"fy_mean_over_buoyancy": [0-9.]{6}|"returned": [0-9]*' \
    | tr '\n' ' '; echo
}
# the rows of the sphere studies: no warm start with 5 divergence iterations, and issue #6's recipe for filtered
OFF5='{"warm_start": "off", "min_divergence_iterations": 5}'
CALM='"warm_start": "filtered", "filter_blend": 0.01, "min_density_iterations": 20, "min_divergence_iterations": 8, "warm_start_clamp": 1.0'
# the paper's sphere from one settled state, 900 steps a row, series kept: $1 the state's name (…damped…: 2 s damped then
# 2 s free, else 4 s free), then more warmstart.py arguments up to --, then the rows (SolverParams JSON)
sphere_state() {
  local r=$1 prep="--settle 4" extra=(); shift
  case $r in *damped*) prep="--settle 2 --settle-damping 0.02 --free-after 2";; esac
  while [ "$1" != "--" ]; do extra+=("$1"); shift; done; shift
  timeout 110 python3 benchmarks/warmstart.py $prep "${extra[@]}" --steps 900 --discard 50 --only rows --series-all \
    --out "$res/sphere_$r" --rows "$@" 2>&1 | rowsum; pack
}
case $stage in
  solver)
    python3 benchmarks/gpu_check.py 2>&1 | quiet | tee "$res/gpu_check.txt"
    timeout 200 python3 benchmarks/step_time.py --steps 40 --warmup 10 --json "$res/step_time.json" --out "$res/step_time.md" 2>&1 | quiet | tail -22
    timeout 300 python3 benchmarks/warmstart.py --steps 300 --out "$res/warmstart" 2>&1 | quiet | cut -c1-400 | tail -45
    ;;
  lab)
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>&1 | tail -2
    timeout 330 python3 benchmarks/paper_tables.py --out "$res/paper_tables" 2>&1 | quiet | tail -30
    timeout 120 python3 benchmarks/server_polling.py --device cuda --preset dam_break_288k --steps 800 --warmup 100 --out "$res/server_polling" 2>&1 | quiet | tail -12
    timeout 120 python3 benchmarks/viewer_clients.py --device cuda:0 --steps 200 --out "$res/viewer_clients" 2>&1 | quiet | tail -12
    ;;
  perf)
    timeout 120 python3 benchmarks/step_time.py --steps 40 --warmup 10 --json "$res/step_time.json" --out "$res/step_time.md" 2>&1 | quiet | tail -12
    timeout 120 python3 benchmarks/whole_run.py --modes splishsplash,filtered --json "$res/run_288k_5s.json" 2>&1 | quiet | cut -c1-700
    timeout 60 python3 benchmarks/feature_cost.py --json "$res/feature_cost.json" 2>&1 | quiet | tail -5
    timeout 330 python3 benchmarks/paper_tables.py --out "$res/paper_tables" 2>&1 | quiet | tail -40
    ;;
  check)
    timeout 200 python3 benchmarks/pass_micro.py --layouts vec4 --variants current,cellwise --steps vec4:current,vec4:cellwise,vec4:bd64,vec4:current:xyz:cells,vec4:cellwise:xyz:cells,vec4:current --json "$res/micro_rows.json" 2>&1 | quiet | tail -9
    timeout 120 python3 benchmarks/step_time.py --steps 40 --warmup 10 --json "$res/step_time.json" --out "$res/step_time.md" 2>&1 | quiet | tail -12
    timeout 60 python3 benchmarks/whole_run.py --modes splishsplash --pinned --json "$res/run_288k_5s_pinned.json" 2>&1 | quiet | cut -c1-700
    timeout 60 python3 benchmarks/whole_run.py --modes splishsplash --json "$res/run_288k_5s_free.json" 2>&1 | quiet | cut -c1-700
    timeout 60 python3 benchmarks/kernel_profile.py --scene 1m --variants default,cells --json "$res/profile.json" 2>&1 | quiet | tail -44
    ;;
  final)
    timeout 120 python3 benchmarks/advance_check.py 2>&1 | quiet | tail -3
    for b in 1 50; do
      timeout 60 python3 benchmarks/whole_run.py --modes splishsplash --pinned --batch $b --json "$res/run_288k_5s_pinned_b$b.json" 2>&1 | quiet | cut -c1-600
    done
    timeout 60 python3 benchmarks/whole_run.py --modes splishsplash,filtered --batch 50 --json "$res/run_288k_5s_free_b50.json" 2>&1 | quiet | cut -c1-600
    ;;
  next)
    # what the next session measures first: GPU = CPU, then κ/ρ in x.w and the boundary cell walk against the default
    timeout 60 python3 benchmarks/gpu_check.py 2>&1 | quiet | tail -2
    timeout 200 python3 benchmarks/pass_micro.py --layouts vec4,vec4_kappa --variants current --steps vec4:current,vec4_kappa:current,vec4:current:xyz:bcells,vec4_kappa:current:xyz:bcells,vec4:current --json "$res/micro_next.json" 2>&1 | quiet | tail -8
    timeout 90 python3 benchmarks/kernel_profile.py --scene 1m --variants default,vec4_kappa,bcells --json "$res/profile_next.json" 2>&1 | quiet | grep -E "^##|apply|density_source|build_lists"
    timeout 60 python3 benchmarks/whole_run.py --modes splishsplash --pinned --numerics '{"layout": "vec4_kappa"}' --batch 50 --json "$res/run_288k_5s_pinned_kappa.json" 2>&1 | quiet | cut -c1-500
    timeout 60 python3 benchmarks/whole_run.py --modes splishsplash --pinned --batch 50 --json "$res/run_288k_5s_pinned.json" 2>&1 | quiet | cut -c1-500
    ;;
  shared)
    timeout 240 python3 benchmarks/storage_compare.py --json "$res/storage_compare.json" 2>&1 | quiet | tail -12
    timeout 90 python3 benchmarks/kernel_profile.py --scene 1m --variants default,bshared --json "$res/profile_shared.json" 2>&1 | quiet | grep -E "^##|apply|density_source|build_lists"
    for st in lists shared; do
      timeout 60 python3 benchmarks/whole_run.py --modes splishsplash --pinned --numerics "{\"boundary_storage\": \"$st\"}" --batch 50 --json "$res/run_288k_5s_pinned_$st.json" 2>&1 | quiet | cut -c1-400
    done
    timeout 90 python3 benchmarks/whole_run.py --modes splishsplash --numerics '{"boundary_storage": "shared"}' --json "$res/run_288k_5s_free_shared.json" 2>&1 | quiet | cut -c1-600
    ;;
  fused)
    # the divergence mask in the density/α pass (the default) against its own pass, per kernel (alternating)
    timeout 200 python3 benchmarks/pass_micro.py --layouts vec4 --variants current,unfused --steps vec4:current,vec4:unfused,vec4:current,vec4:unfused --json "$res/micro_fused.json" 2>&1 | quiet | tail -6
    ;;
  last)
    # the least that answers the open questions, for the device time left: filtered with the clamp on the 288 k dam break,
    # the sphere with minimum divergence iterations, the pinned step by warm start and storage, memory with shared lists
    timeout 60 python3 benchmarks/whole_run.py --modes filtered --params '{"warm_start_clamp": 1.0}' --json "$res/run_288k_5s_free_filtered_clamp1.json" 2>&1 | quiet | cut -c1-400; pack
    timeout 110 python3 benchmarks/pinned_variants.py --spacing 0.05 --steps 15 --json "$res/pinned_variants.json" 'skip={"numerics": {"boundary_storage": "lists"}, "codegen": {"fuse_divergence_mask": false}}' \
      'verify={"numerics": {"verify_at_cap": true, "boundary_storage": "lists"}, "codegen": {"fuse_divergence_mask": false}}' \
      'fused={"numerics": {"boundary_storage": "lists"}}' 'shared_fused={}' 2>&1 | quiet | tail -10; pack
    timeout 25 python3 benchmarks/storage_compare.py --spacings 0.05 --storages lists,shared --steps 5 --json "$res/storage_compare.json" 2>&1 | quiet | tail -4; pack
    timeout 80 python3 benchmarks/warmstart.py --steps 300 --discard 50 --only last --out "$res/warmstart_last" 2>&1 | grep --line-buffered group | cut -c1-330; pack
    ;;
  dam)
    # the sphere's winning filtered settings (blend 0.01, minimums 20 + 8) and the clamp on the 288 k dam break, with the
    # SPlisHSPlasH warm start as the baseline in the same call (GPU runs are not reproducible: each repeat is a new sample)
    damrun splishsplash '{}' 1; pack
    sets=('{"warm_start_clamp": 1.0}' '{"filter_blend": 0.01, "warm_start_clamp": 1.0}' '{"filter_blend": 0.01}'
          '{"filter_blend": 0.01, "warm_start_clamp": 1.0, "min_density_iterations": 20, "min_divergence_iterations": 8}' '{"warm_start_clamp": 0.5}')
    for p in "${sets[@]}"; do
      for r in 1 2 3; do damrun filtered "$p" $r; done; pack
    done
    damrun splishsplash '{}' 2
    ;;
  dam2)
    # more repeats of the two candidates that finished every run of stage dam (blend 0.01 with and without the clamp), the
    # sphere's exact settings (blend 0.01, 20 + 8, no clamp) on the dam break, and those settings on the sphere with the clamp
    damrun splishsplash '{}' 3; pack
    for r in 4 5 6 7; do damrun filtered '{"filter_blend": 0.01}' $r; done; pack
    for r in 1 2; do damrun filtered '{"filter_blend": 0.01, "min_density_iterations": 20, "min_divergence_iterations": 8}' $r; done; pack
    for r in 4 5 6; do damrun filtered '{"filter_blend": 0.01, "warm_start_clamp": 1.0}' $r; done; pack
    timeout 150 python3 benchmarks/warmstart.py --steps 300 --discard 50 --only rows --out "$res/warmstart_rows" --rows '{"warm_start": "splishsplash"}' \
      '{"warm_start": "filtered", "filter_blend": 0.01}' \
      '{"warm_start": "filtered", "filter_blend": 0.01, "min_density_iterations": 20, "min_divergence_iterations": 8}' \
      '{"warm_start": "filtered", "filter_blend": 0.01, "min_density_iterations": 20, "min_divergence_iterations": 8, "warm_start_clamp": 1.0}' \
      2>&1 | grep --line-buffered -E '^\{|settled' | cut -c1-400
    ;;
  eject)
    # is an "explosion" after the far-wall impact one particle thrown out, or a blow-up? The same runs with the failure
    # speed out of reach (Numerics.max_speed 10 000 m/s): lost particles, largest speed and the energy tell
    for p in '{"warm_start": "splishsplash"}' '{"warm_start": "filtered", "filter_blend": 0.01, "warm_start_clamp": 1.0}' '{"warm_start": "filtered", "warm_start_clamp": 1.0}'; do
      for r in 1 2 3; do whole "eject_$(stem "$p")_$r" "$(mode_of "$p")" "$p" --numerics '{"max_speed": 10000}' --energy-every 100; done; pack
    done
    ;;
  eject2)
    # Numerics.max_ejected = 10 (a thrown particle is taken out and counted, the 11th fails the run) on the 288 k dam break,
    # every candidate warm start; then the sphere's rows from two more settled states (the spread of std F_y between states)
    for p in '{"warm_start": "splishsplash"}' '{"warm_start": "filtered", "warm_start_clamp": 1.0}' '{"warm_start": "filtered", "filter_blend": 0.01}' \
             '{"warm_start": "filtered", "filter_blend": 0.01, "warm_start_clamp": 1.0}'; do
      for r in 1 2 3 4; do whole "eject10_$(stem "$p")_$r" "$(mode_of "$p")" "$p" --numerics '{"max_ejected": 10}' --energy-every 100; done; pack
    done
    for r in 1 2; do
      timeout 100 python3 benchmarks/warmstart.py --steps 300 --discard 50 --only rows --out "$res/warmstart_rows_$r" --rows \
        '{"warm_start": "off", "min_divergence_iterations": 5}' '{"warm_start": "splishsplash"}' \
        '{"warm_start": "filtered", "filter_blend": 0.01, "min_density_iterations": 20, "min_divergence_iterations": 8}' \
        '{"warm_start": "filtered", "filter_blend": 0.01, "min_density_iterations": 20, "min_divergence_iterations": 8, "warm_start_clamp": 1.0}' \
        2>&1 | rowsum; pack
    done
    ;;
  sphere_next)
    # the paper's sphere from four settled states, two settled freely for 4 s and two with a damped settling phase (2 % of
    # the velocity removed a step for 2 s) then 2 s of free steps, as run at 2f6176b (the sphere's particles at R − d/2,
    # fluid free to leak in); result: the damped preparation does not calm the paper's tank (results/sphere_h100/next)
    for r in free1 free2 damped1 damped2; do
      sphere_state $r --scene '{"shell_offset": 0.0, "keep_fluid_out": false}' -- "$OFF5" "{$CALM}" '{"warm_start": "splishsplash"}'
    done
    python3 benchmarks/sphere_states.py "$res"/sphere_*/rows.json --series
    ;;
  sphere_shell)
    # the sphere's particles moved out by s·d (ImmersedSphere.shell_offset), fluid free to leak in (results/sphere_h100/shell)
    for r in s0.06free s0.06damped s0.1free; do
      sphere_state $r --shell-offset "$(echo "$r" | grep -o -E '0\.[0-9]+')" --scene '{"keep_fluid_out": false}' -- \
        "$OFF5" "{$CALM}" '{"warm_start": "splishsplash"}'
    done
    python3 benchmarks/sphere_states.py "$res"/sphere_*/rows.json --series
    ;;
  sphere_keep)
    # the defaults since f2f1930: shell_offset 0.06, fluid put back out of the sphere every step (keep_fluid_out); where the
    # fastest particles are now, then the rows from five states, four free and one damped (results/sphere_h100/keep)
    timeout 120 python3 benchmarks/sphere_fastest.py --settle 4 --steps 300 --json "$res/fastest.json" "$OFF5" "{$CALM}" 2>&1 \
      | grep '^{' | cut -c1-1000; pack
    for r in free1 free2 free3 free4 damped1; do
      sphere_state $r -- "$OFF5" "{$CALM}" "{${CALM/20, \"min_divergence_iterations\": 8/12, \"min_divergence_iterations\": 5}}" '{"warm_start": "splishsplash"}'
    done
    python3 benchmarks/sphere_states.py "$res"/sphere_*/rows.json --series
    ;;
  pareto)
    # run time against error at the paper's size with the sphere's defaults since f2f1930 and the calm recipe (pareto.py)
    timeout 300 python3 benchmarks/pareto.py --device cuda:0 --scale paper --title "paper's size, H100" --out "$res/pareto" 2>&1 | quiet | tail -50
    ;;
  experiments)
    # the paper's Tables 5–7 through POST /experiments (fastapi and httpx from the .whl wheels)
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>&1 | tail -2
    timeout 560 python3 benchmarks/paper_experiments.py --device cuda:0 --out "$res/paper_experiments" 2>&1 | quiet | tail -40
    ;;
  stability)
    timeout 200 python3 benchmarks/warmstart.py --steps 300 --discard 50 --only T7,filt --out "$res/warmstart" 2>&1 | quiet | cut -c1-330 | tail -20
    timeout 120 python3 benchmarks/whole_run.py --time 20 --modes splishsplash --energy-every 100 --json "$res/run_288k_20s.json" 2>&1 | quiet | cut -c1-700
    timeout 150 python3 benchmarks/whole_run.py --time 20 --modes splishsplash --params '{"adaptive_dt": true}' --energy-every 100 --json "$res/run_288k_20s_adaptive.json" 2>&1 | quiet | cut -c1-700
    timeout 60 python3 benchmarks/kernel_profile.py --scene 1m --variants default --json "$res/profile.json" 2>&1 | quiet | tail -20
    ;;
esac
pack
ls -la "$res"
