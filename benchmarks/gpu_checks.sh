#!/usr/bin/env bash
# GPU checks that are not suite cases, for one device call (after warp's install on the warm machine):
#   pair        benchmarks/refactor_check.py in gpucmp/old (a copy of an older commit's solver/ and server/, carried)
#               and in this tree, one after the other: the speed and memory that a change must not lose
#   gpu-tests   pytest -m gpu over the test files that mark GPU tests (not all of tests/: the machine lacks the
#               test-only packages some other files import), its junit XML beside the log
#   SUITE:CASE[,CASE...]  those cases of a suite, rows to $OUT/SUITE.jsonl
# Stages run in the order given while the call's budget (BUDGET s, default 570) lasts; each writes under $OUT at once.
# Preparing gpucmp/old here:  git archive COMMIT solver server | tar -x -C gpucmp/old; cp benchmarks/refactor_check.py gpucmp/old/benchmarks/
set -u
export PYTHONPATH=/tmp/site:$PWD
start=$(date +%s)
left() { echo $(( ${BUDGET:-570} - ($(date +%s) - start) )); }
nvidia-smi --query-gpu=name,driver_version,clocks.sm --format=csv | tee -a "$OUT/card.txt"
pair() {
  local t
  for tree in gpucmp/old .; do
    t=$(( $(left) - 20 )); [[ $t -gt 40 ]] || return
    label=$([[ $tree == . ]] && echo new || echo old)
    (cd "$tree" && PYTHONPATH=/tmp/site:$PWD timeout $((t < 150 ? t : 150)) python3 -m benchmarks.refactor_check --label $label --time 5 2>&1 \
      | tee -a "$OUT/pair-full.txt" | grep "^$label\." | tee -a "$OUT/pair.log")
  done
}
for stage in "$@"; do
  echo "== $stage ($(left) s left)"
  case $stage in
    pair) pair ;;
    gpu-tests) t=$(( $(left) - 20 )); [[ $t -gt 60 ]] && timeout $((t < 200 ? t : 200)) python3 -m pytest -q -p no:cacheprovider -m gpu \
                 $(grep -l "mark.gpu" tests/test_*.py) --junitxml="$OUT/gpu-tests.xml" > "$OUT/gpu-tests.txt" 2>&1; tail -5 "$OUT/gpu-tests.txt" ;;
    *:*) suite=${stage%%:*}; t=$(( $(left) - 10 ))
         [[ $t -gt 30 ]] && timeout $t python3 -m benchmarks "$suite" --device cuda:0 $(echo "${stage#*:}" | tr , '\n' | sed 's/^/--case /') \
           --out "$OUT/$suite.jsonl" 2>&1 | grep "^$suite\." ;;
    *) echo "gpu_checks.sh: unknown stage $stage" >&2 ;;
  esac
done
echo "elapsed $(( $(date +%s) - start )) s"
