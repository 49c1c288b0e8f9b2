#!/usr/bin/env bash
# Makes every secret of a secured bus into DIR: the certificates of make-certs.sh, random passwords
# for the roles (credentials.txt for the router, <role>-usrpwd.json5 for each client), and, for
# hosts that do not mount DIR at /run/secrets, local/ copies of the shipped configurations with
# their paths pointing into DIR (local/<role>-mtls.json5 for each client).
#   deploy/zenoh/make-secrets.sh DIR [HOSTNAME...]
# docker-compose.secure.yml mounts ./deploy/zenoh/secrets as the containers' /run/secrets.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
dir=${1:?usage: make-secrets.sh DIR [HOSTNAME...]}
shift
"$here/make-certs.sh" "$dir" "$@" > /dev/null
dir=$(cd "$dir" && pwd)
umask 077
password() { openssl rand -hex 24; }
: > "$dir/credentials.txt"
for role in coordinator worker observer; do
    p=$(password)
    printf '%s:%s\n' "$role" "$p" >> "$dir/credentials.txt"
    printf '{ transport: { auth: { usrpwd: { user: "%s", password: "%s" } } } }\n' "$role" "$p" > "$dir/$role-usrpwd.json5"
done
mkdir -p "$dir/local"
for f in router-mtls.json5 router-usrpwd.json5; do
    sed "s#/run/secrets/#$dir/#g" "$here/$f" > "$dir/local/$f"
done
for role in coordinator worker observer; do
    sed -e "s#/run/secrets/client\.#$dir/$role.#g" -e "s#/run/secrets/#$dir/#g" "$here/client-mtls.json5" \
        > "$dir/local/$role-mtls.json5"
done
# The containers run as uid 10001: let them read what is mounted (the directory stays private).
if [ "$(id -u)" = 0 ]; then chown -R 10001:10001 "$dir"; fi
chmod 700 "$dir"
echo "wrote the bus's secrets into $dir (certificates, credentials.txt, <role>-usrpwd.json5, local/*.json5)"
