#!/usr/bin/env bash
# Packs Ray (the `ray` extra) for a GPU machine that reaches no package index and takes at most
# 64 MiB per call: Ray's wheel (about 79 MB) travels in two halves, in two calls made back to back
# on the same warm machine (its /tmp survives between calls):
#   call 1: carry [".device/ray1"]   command: bash .device/ray1/stash.sh
#   call 2: carry [".device/ray2"]   command: bash .device/ray2/install.sh && export PYTHONPATH=/tmp/site:$PWD && ...
# install.sh joins the halves and installs Ray and its dependencies into /tmp/site (beside warp, if
# that is there already); later calls on the same machine need only PYTHONPATH=/tmp/site:$PWD.
#
# usage (from the project root): bash benchmarks/ray_wheels.sh [EXTRA_PACKAGE==VERSION ...]
# Extra packages go with the second half: benchmarks/ray_overhead.py needs `fastapi httpx meshio` beside warp.
# Needs: pip, split. PY / RAY_VERSION override the target Python (3.12) and Ray's version (pyproject's pin).
set -euo pipefail
root=$(git rev-parse --show-toplevel)
PY=${PY:-3.12}
RAY_VERSION=${RAY_VERSION:-$(grep -o '"ray==[0-9.]*"' "$root/pyproject.toml" | tr -d '"' | cut -d= -f3)}
PLAT=(--platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64)

rm -rf "$root/.device/ray1" "$root/.device/ray2"
mkdir -p "$root/.device/ray1" "$root/.device/ray2/wheels"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
python3 -m pip download -q --only-binary=:all: --python-version "$PY" --implementation cp "${PLAT[@]}" \
  -d "$tmp" "ray==$RAY_VERSION" "$@"
# the GPU image has numpy already: keep its version
rm -f "$tmp"/numpy-*
ray_whl=$(ls "$tmp"/ray-"$RAY_VERSION"-*.whl)
name=$(basename "$ray_whl")
split -n 2 -d "$ray_whl" "$tmp/ray.part"
mv "$tmp/ray.part00" "$root/.device/ray1/"
mv "$tmp/ray.part01" "$root/.device/ray2/"
rm -f "$ray_whl"
mv "$tmp"/*.whl "$root/.device/ray2/wheels/"
echo "$name" >"$root/.device/ray2/wheel_name"

cat >"$root/.device/ray1/stash.sh" <<'EOF'
#!/usr/bin/env bash
# Runs on the GPU machine: keeps the first half of Ray's wheel in /tmp/devray for the next call.
set -euo pipefail
mkdir -p /tmp/devray
cp "$(dirname "$0")/ray.part00" /tmp/devray/
echo "first half of Ray stashed; now carry .device/ray2 and run .device/ray2/install.sh"
EOF

cat >"$root/.device/ray2/install.sh" <<'EOF'
#!/usr/bin/env bash
# Runs on the GPU machine: joins Ray's wheel and installs it with its dependencies into /tmp/site.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
if PYTHONPATH=/tmp/site python3 -c 'import ray' 2>/dev/null; then
  echo "ray already installed in /tmp/site"
  exit 0
fi
if [[ ! -f /tmp/devray/ray.part00 ]]; then
  echo "install.sh: the first half is missing: run .device/ray1/stash.sh (carrying .device/ray1) in the call just before this one" >&2
  exit 3
fi
mkdir -p /tmp/site /tmp/devray/whl
cat /tmp/devray/ray.part00 "$here/ray.part01" >"/tmp/devray/whl/$(cat "$here/wheel_name")"
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site \
  /tmp/devray/whl/*.whl "$here"/wheels/*.whl
PYTHONPATH=/tmp/site python3 -c 'import ray; print("ray", ray.__version__, "ready in /tmp/site")'
EOF
chmod +x "$root/.device/ray1/stash.sh" "$root/.device/ray2/install.sh"
du -sh "$root/.device/ray1" "$root/.device/ray2"
