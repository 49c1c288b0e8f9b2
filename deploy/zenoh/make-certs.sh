#!/usr/bin/env bash
# Makes the certificates of mutual TLS on the bus, with openssl: a local certificate authority, a
# router certificate for the names given, and one client certificate per role, whose common name
# is the role the router's access control grants (router-mtls.json5): coordinator (or each name in
# COORDINATORS), worker, observer.
#   deploy/zenoh/make-certs.sh DIR [HOSTNAME...]     (default names: localhost, router)
# Keep ca.key offline once the certificates are made; give each client ca.crt and its role's
# certificate and key (mounted as /run/secrets/client.crt and client.key), the router ca.crt,
# router.crt and router.key.
set -euo pipefail
dir=${1:?usage: make-certs.sh DIR [HOSTNAME...]}
shift
names=("$@")
[ ${#names[@]} -gt 0 ] || names=(localhost router)
command -v openssl > /dev/null || { echo "make-certs.sh needs openssl" >&2; exit 1; }
mkdir -p "$dir"
umask 077
san=$(printf 'DNS:%s,' "${names[@]}")IP:127.0.0.1
openssl req -x509 -newkey rsa:2048 -nodes -keyout "$dir/ca.key" -out "$dir/ca.crt" -days 825 \
    -subj "/CN=suspension-opt bus CA" 2> /dev/null
# issue NAME COMMON_NAME EXTENSIONS
issue() {
    openssl req -newkey rsa:2048 -nodes -keyout "$dir/$1.key" -out "$dir/$1.csr" -subj "/CN=$2" 2> /dev/null
    printf '%s\n' "$3" > "$dir/$1.ext"
    openssl x509 -req -in "$dir/$1.csr" -CA "$dir/ca.crt" -CAkey "$dir/ca.key" -CAcreateserial \
        -out "$dir/$1.crt" -days 825 -extfile "$dir/$1.ext" 2> /dev/null
    rm -f "$dir/$1.csr" "$dir/$1.ext"
}
issue router "${names[0]}" "subjectAltName=$san
extendedKeyUsage=serverAuth"
# One certificate per coordinator (COORDINATORS, default `coordinator`: its common name is the owner
# of its runs) and one per other role.
for role in ${COORDINATORS:-coordinator} worker observer; do
    issue "$role" "$role" "extendedKeyUsage=clientAuth"
done
rm -f "$dir/ca.srl"
chmod 644 "$dir"/*.crt
echo "wrote into $dir: ca.crt; router.crt, router.key (names ${names[*]}); coordinator, worker, observer .crt/.key; ca.key (keep it offline)"
