# Sourced by the GPU scripts: installs the carried .whl/ into /tmp/site (no index, no deps) and
# puts it on PYTHONPATH. One wheel per project, the lowest version: pip refuses a folder that
# holds two versions of one project (pyopengl 3.1.10 and 4.0.0).
WHEELS=$(ls .whl/*.whl | sort -V | awk -F/ '{split($NF, a, "-"); n = tolower(a[1]); if (!(n in seen)) {seen[n] = 1; print}}')
[ -d /tmp/site/flax ] || python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site $WHEELS || return 1
export PYTHONPATH=/tmp/site:$PWD
