#!/usr/bin/env bash
# Installs zenohd 1.10.2 once per machine into ZENOHD_ROOT (default /var/tmp/zenohd, outside any
# checkout, so fresh clones reuse it) and prints the binary's path. Used by .ci/run,
# deploy/images/build.sh and the tests (which, outside .ci/run, only ask: ZENOHD_INSTALL=no).
#
# It is built with the transports this project uses and nothing else (tcp, tls, user/password;
# zenohd's own manifest takes zenoh without default features): QUIC, WebSocket, UDP, unix
# sockets, compression and public-key authentication would more than double the build, and no
# configuration of ours names them. Access control, plugins loading and the admin space are part
# of zenoh's core and stay. ZENOHD_FEATURES overrides the list.
set -euo pipefail
root=${ZENOHD_ROOT:-/var/tmp/zenohd}
features=${ZENOHD_FEATURES:-zenoh/transport_tcp,zenoh/transport_tls,zenoh/auth_usrpwd}
if [ ! -x "$root/bin/zenohd" ]; then
    # ZENOHD_INSTALL=no: only say where an installed one is (the tests' fallback asks this way).
    if [ "${ZENOHD_INSTALL:-yes}" = no ]; then
        echo "zenohd 1.10.2 is not installed in $root" >&2
        exit 1
    fi
    echo "installing zenohd 1.10.2 into $root (once per machine; features $features)" >&2
    CARGO_TARGET_DIR=${ZENOHD_TARGET_DIR:-/var/tmp/zenohd-target} \
        cargo install zenohd --version 1.10.2 --locked --no-default-features --features "$features" \
        --root "$root" >&2
fi
echo "$root/bin/zenohd"
