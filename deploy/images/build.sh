#!/usr/bin/env bash
# Builds the images suspension-opt/{coordinator,worker,zenohd}:local without any registry: each is
# FROM scratch with its binary, the shared libraries the binary links (from ldd), and a non-root
# user. The Rust binaries are built once on the host; zenohd 1.10.2 is installed from crates.io.
#   deploy/images/build.sh            (CARGO_TARGET_DIR and ZENOHD_ROOT are honoured)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
target=${CARGO_TARGET_DIR:-$root/target}
zenohd_root=${ZENOHD_ROOT:-/var/tmp/zenohd}

cargo build --release --manifest-path "$root/Cargo.toml" -p coordinator -p worker
zenohd=$(ZENOHD_ROOT="$zenohd_root" "$root/deploy/zenoh/install-zenohd.sh")

# stage NAME ENTRYPOINT BINARY...: a rootfs with the binaries and their libraries, then the image.
stage() {
    local name=$1 entry=$2
    shift 2
    local dir
    dir=$(mktemp -d)
    mkdir -p "$dir/usr/local/bin" "$dir/etc" "$dir/tmp" "$dir/home/app" "$dir/out"
    for bin in "$@"; do
        cp "$bin" "$dir/usr/local/bin/"
        strip --strip-debug "$dir/usr/local/bin/$(basename "$bin")"
        for lib in $(ldd "$bin" | awk '/=>/ { print $3 } /ld-linux/ { print $1 }'); do
            mkdir -p "$dir$(dirname "$lib")"
            cp -L "$lib" "$dir$lib"
        done
    done
    echo "app:x:10001:10001::/home/app:/nonexistent" > "$dir/etc/passwd"
    echo "app:x:10001:" > "$dir/etc/group"
    chmod 1777 "$dir/tmp"
    chown -R 10001:10001 "$dir/home/app" "$dir/out"
    cat > "$dir/Dockerfile" <<DOCKERFILE
FROM scratch
COPY --chown=0:0 . /
USER 10001:10001
WORKDIR /home/app
ENTRYPOINT ["/usr/local/bin/$entry"]
DOCKERFILE
    docker build --quiet --tag "suspension-opt/$name:local" "$dir" > /dev/null
    rm -rf "$dir"
    echo "built suspension-opt/$name:local ($(docker image inspect --format '{{.Size}}' "suspension-opt/$name:local") bytes)"
}

stage coordinator coordinator "$target/release/coordinator"
stage worker worker "$target/release/worker"
# The router image carries the worker binary too, for its health check (worker --probe).
stage zenohd zenohd "$zenohd" "$target/release/worker"
