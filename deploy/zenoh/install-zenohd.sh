#!/usr/bin/env bash
# Installs zenohd 1.10.2 once per machine (cargo install --locked, several minutes) into
# ZENOHD_ROOT (default /var/tmp/zenohd, outside any checkout, so fresh clones reuse it) and prints
# the binary's path. Used by .ci/run, deploy/images/build.sh and the tests.
set -euo pipefail
root=${ZENOHD_ROOT:-/var/tmp/zenohd}
if [ ! -x "$root/bin/zenohd" ]; then
    echo "installing zenohd 1.10.2 into $root (once per machine)" >&2
    CARGO_TARGET_DIR=${ZENOHD_TARGET_DIR:-/var/tmp/zenohd-target} \
        cargo install zenohd --version 1.10.2 --locked --root "$root" >&2
fi
echo "$root/bin/zenohd"
