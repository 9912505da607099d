#!/usr/bin/env bash
# The GPU call this session prepared and could not run (no machine came): the rebuilt solver against 8241214 side by
# side (issue 15's "must not change"), the GPU tests (issue 17), a second pair, then the defaults suite (issue 15 item 1).
#
# Here, first:   bash benchmarks/device-wheels.sh tqdm pytest pluggy iniconfig packaging
#                mkdir -p gpucmp/old && git archive 8241214 solver server | tar -x -C gpucmp/old \
#                  && mkdir -p gpucmp/old/benchmarks && cp benchmarks/refactor_check.py gpucmp/old/benchmarks/
#                (gpucmp/ is ignored: add it to .git/info/exclude and carry it)
# Then, on the device, two calls back to back:
#   carry [".device/p1"]             bash .device/p1/stash.sh
#   carry [".device/p2", "gpucmp"]   bash .device/p2/install.sh && bash benchmarks/gpu_first_call.sh
set -u
export PYTHONPATH=/tmp/site:$PWD
start=$(date +%s)
left() { echo $(( ${BUDGET:-570} - ($(date +%s) - start) )); }
nvidia-smi --query-gpu=name,driver_version,clocks.sm --format=csv | tee $OUT/card.txt
pair() {
  (cd gpucmp/old && PYTHONPATH=/tmp/site:$PWD timeout 110 python3 benchmarks/refactor_check.py --label old --time 5 2>&1 | grep "^old\." | tee -a $OUT/cmp.log)
  (PYTHONPATH=/tmp/site:$PWD timeout 110 python3 benchmarks/refactor_check.py --label new --time 5 2>&1 | grep "^new\." | tee -a $OUT/cmp.log)
}
pair
timeout 170 python3 -m pytest -q -p no:cacheprovider -m gpu tests/test_gpu.py --junitxml=$OUT/gpu-tests.xml > $OUT/gpu-tests.txt 2>&1
tail -15 $OUT/gpu-tests.txt
[[ $(left) -gt 150 ]] && pair
t=$(( $(left) - 10 ))
[[ $t -gt 30 ]] && timeout $t python3 -m benchmarks defaults --device cuda:0 --case sphere_default --case sphere_filtered --case sphere_filtered_compressed \
   --case dam_288k_5s_default --case dam_288k_5s_filtered --case dam_288k_5s_filtered_compressed --out $OUT/defaults.jsonl 2>&1 | grep "^defaults\." | tee $OUT/defaults.log
echo "elapsed $(( $(date +%s) - start )) s"
