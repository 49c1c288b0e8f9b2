#!/usr/bin/env bash
# Makes every secret of a secured bus into DIR: the certificates of make-certs.sh, random passwords
# for the roles (credentials.txt for the router, <role>-usrpwd.json5 for each client), the router
# configurations for the coordinators made (router-mtls.json5, router-usrpwd.json5), and, for
# hosts that do not mount DIR at /run/secrets, local/ copies of the configurations with their
# paths pointing into DIR (local/<role>-mtls.json5 for each client).
#   [COORDINATORS="lab-a lab-b"] deploy/zenoh/make-secrets.sh DIR [HOSTNAME...]
# Each coordinator gets a certificate and a password of its own (default: one, named
# `coordinator`), and the router configurations give each the keys of its own runs only
# (suspension-opt/NAME.$*/...), so one coordinator's credentials cannot serve another's runs.
# Names are 1 to 32 characters of [A-Za-z0-9_-] other than `worker` and `observer`.
# docker-compose.secure.yml mounts ./deploy/zenoh/secrets as the containers' /run/secrets.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
dir=${1:?usage: [COORDINATORS="a b"] make-secrets.sh DIR [HOSTNAME...]}
shift
coordinators=${COORDINATORS:-coordinator}
for name in $coordinators; do
    if ! [[ $name =~ ^[A-Za-z0-9_-]{1,32}$ ]] || [ "$name" = worker ] || [ "$name" = observer ]; then
        echo "make-secrets.sh: \`$name\` cannot name a coordinator (1 to 32 of [A-Za-z0-9_-], not worker or observer)" >&2
        exit 1
    fi
done
COORDINATORS=$coordinators "$here/make-certs.sh" "$dir" "$@" > /dev/null
dir=$(cd "$dir" && pwd)
umask 077
password() { openssl rand -hex 24; }
: > "$dir/credentials.txt"
for role in $coordinators worker observer; do
    p=$(password)
    printf '%s:%s\n' "$role" "$p" >> "$dir/credentials.txt"
    printf '{ transport: { auth: { usrpwd: { user: "%s", password: "%s" } } } }\n' "$role" "$p" > "$dir/$role-usrpwd.json5"
done
# A router configuration with the blocks between "BEGIN OWNER coordinator" and "END OWNER" written
# once per coordinator, its name in place of `coordinator` as an owner (rule ids, key prefixes,
# subjects).
expand_owners() {
    awk -v names="$coordinators" '
        /\/\/ BEGIN OWNER coordinator/ { inblock = 1; block = ""; next }
        inblock && /\/\/ END OWNER/ {
            n = split(names, list, " ")
            for (i = 1; i <= n; i++) {
                b = block
                gsub(/@coordinator"/, "@" list[i] "\"", b)
                gsub(/suspension-opt\/coordinator\./, "suspension-opt/" list[i] ".", b)
                gsub(/\["coordinator"\]/, "[\"" list[i] "\"]", b)
                printf "%s", b
            }
            inblock = 0
            next
        }
        inblock { block = block $0 "\n"; next }
        { print }
    ' "$1"
}
mkdir -p "$dir/local"
for f in router-mtls.json5 router-usrpwd.json5; do
    expand_owners "$here/$f" > "$dir/$f"
    sed "s#/run/secrets/#$dir/#g" "$dir/$f" > "$dir/local/$f"
done
for role in $coordinators worker observer; do
    sed -e "s#/run/secrets/client\.#$dir/$role.#g" -e "s#/run/secrets/#$dir/#g" "$here/client-mtls.json5" \
        > "$dir/local/$role-mtls.json5"
done
# The containers run as uid 10001: let them read what is mounted (the directory stays private).
if [ "$(id -u)" = 0 ]; then chown -R 10001:10001 "$dir"; fi
chmod 700 "$dir"
echo "wrote the bus's secrets into $dir for coordinators $coordinators (certificates, credentials.txt, <role>-usrpwd.json5, router-*.json5, local/*.json5)"
