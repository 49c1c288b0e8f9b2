#!/usr/bin/env bash
# The Python package's CI: a fresh virtual environment with the pinned tools (their wheels cached
# outside the checkout), the package built by maturin and installed with pip from python/, the
# project's binaries and zenohd for the tests that compare against the CLI, then pytest.
# Ends with a plain line "python tests: N passed, N failed"; exits non-zero on any failure.
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(dirname "$here")
venv=${SUSPENSION_VENV:-/var/tmp/suspension-venv}
export PIP_CACHE_DIR=${PIP_CACHE_DIR:-/var/tmp/suspension-pip-cache}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-/var/tmp/suspension-target}
export PIP_DISABLE_PIP_VERSION_CHECK=1
requirements=(maturin==1.16.0 pytest==9.2.0 numpy==2.4.6 pandas==3.1.1 pymoo==0.6.2 tqdm==4.70.1)
log=$(mktemp)
trap 'rm -f "$log"' EXIT

# step NAME COMMAND...: runs a setup step, its output shown only when it fails.
step() {
    local name=$1
    shift
    if ! "$@" >"$log" 2>&1; then
        tail -n 60 "$log"
        echo "python: $name failed"
        echo "python tests: 0 passed, 1 failed"
        exit 1
    fi
}

rm -rf "$venv"
step "making the virtual environment $venv" python3 -m venv "$venv"
step "installing ${requirements[*]}" "$venv/bin/pip" install "${requirements[@]}"
# maturin's build backend runs `maturin` from PATH.
export PATH="$venv/bin:$PATH"
# The build backend is the pinned maturin just installed (no isolated build environment to fetch).
step "building and installing the package" "$venv/bin/pip" install --no-build-isolation "$here"
# The whole workspace with its tests' features, as the README's test command builds it: after
# that command nothing is rebuilt (building only the two binaries would unify other features).
step "building coordinator and worker" cargo build --release --manifest-path "$repo/Cargo.toml" \
    --workspace --all-targets
zenohd=$(bash "$repo/deploy/zenoh/install-zenohd.sh" 2>"$log") || {
    tail -n 60 "$log"
    echo "python tests: 0 passed, 1 failed"
    exit 1
}
export ZENOHD=$zenohd SUSPENSION_BIN=$CARGO_TARGET_DIR/release

# From the tests' folder, so that `import suspension_opt` is the installed package, not the source.
junit=$(mktemp --suffix .xml)
(cd "$here/tests" && "$venv/bin/pytest" -q -p no:cacheprovider --junitxml "$junit" .)
status=$?
read -r passed failed < <("$venv/bin/python" - "$junit" <<'EOF'
import sys, xml.etree.ElementTree as ET
root = ET.parse(sys.argv[1]).getroot()
suites = [root] if root.tag == "testsuite" else list(root)
n = lambda key: sum(int(s.get(key, 0)) for s in suites)
failed = n("failures") + n("errors")
print(n("tests") - failed - n("skipped"), failed)
EOF
) || { passed=0; failed=1; }
rm -f "$junit"
# pytest's 5 (no test collected) is a failure too.
[ "$status" = 0 ] || [ "$failed" -gt 0 ] || failed=1
echo "python tests: $passed passed, $failed failed"
[ "$status" = 0 ]
