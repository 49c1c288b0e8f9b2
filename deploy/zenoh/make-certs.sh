#!/usr/bin/env bash
# Makes a local certificate authority and a router certificate for TLS on the bus, with openssl.
#   deploy/zenoh/make-certs.sh DIR [HOSTNAME...]     (default names: localhost, router)
set -euo pipefail
dir=${1:?usage: make-certs.sh DIR [HOSTNAME...]}
shift
names=("$@")
[ ${#names[@]} -gt 0 ] || names=(localhost router)
mkdir -p "$dir"
san=$(printf 'DNS:%s,' "${names[@]}")IP:127.0.0.1
openssl req -x509 -newkey rsa:2048 -nodes -keyout "$dir/ca.key" -out "$dir/ca.crt" -days 365 \
    -subj "/CN=suspension-opt bus CA" 2> /dev/null
openssl req -newkey rsa:2048 -nodes -keyout "$dir/router.key" -out "$dir/router.csr" \
    -subj "/CN=${names[0]}" 2> /dev/null
printf 'subjectAltName=%s\n' "$san" > "$dir/router.ext"
openssl x509 -req -in "$dir/router.csr" -CA "$dir/ca.crt" -CAkey "$dir/ca.key" -CAcreateserial \
    -out "$dir/router.crt" -days 365 -extfile "$dir/router.ext" 2> /dev/null
rm -f "$dir/router.csr" "$dir/router.ext" "$dir/ca.srl"
echo "wrote $dir/ca.crt (give it to clients) and $dir/router.crt, $dir/router.key (keep on the router)"
