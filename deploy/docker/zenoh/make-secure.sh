#!/usr/bin/env bash
# Write a ready config folder for a PRIOR deployment with authentication, mutual TLS and access control
# (SECURITY.md): a CA, the router's and each role's certificate, users.txt with a random password per role,
# router.json5 and learner/sim/viewer/policy/robot.json5 from the templates in secure/.
#
#   deploy/docker/zenoh/make-secure.sh OUT [--dir /etc/prior] [--host NAME_OR_IP ...] [--days 825]
#
# OUT        where the files are written (created; existing keys there are never overwritten)
# --dir      where they will be read at run time (default OUT itself; /etc/prior in the containers)
# --host     extra names / addresses of the router's certificate (the host name other machines connect to);
#            router, localhost, 127.0.0.1 and ::1 are always in it
# Needs the openssl command. Keep ca.key off the machines (it signs new certificates); every *.key,
# users.txt and the role files (they hold the passwords) are mode 600.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="" dir="" days=825 hosts=()
while [ $# -gt 0 ]; do
  case "$1" in
    --dir) dir="$2"; shift 2 ;;
    --host) hosts+=("$2"); shift 2 ;;
    --days) days="$2"; shift 2 ;;
    -h|--help) sed -n '2,15p' "$0"; exit 0 ;;
    -*) echo "make-secure.sh: unknown option $1" >&2; exit 2 ;;
    *) [ -z "$out" ] || { echo "make-secure.sh: one OUT folder" >&2; exit 2; }; out="$1"; shift ;;
  esac
done
[ -n "$out" ] || { echo "usage: make-secure.sh OUT [--dir DIR] [--host NAME ...]" >&2; exit 2; }
command -v openssl >/dev/null || { echo "make-secure.sh: needs openssl" >&2; exit 2; }
mkdir -p "$out"
out="$(cd "$out" && pwd)"
dir="${dir:-$out}"
dir="${dir%/}"
roles=(learner sim viewer policy robot)
if [ -e "$out/ca.key" ] || [ -e "$out/users.txt" ]; then
  echo "make-secure.sh: $out already holds keys; remove them first or pick another folder" >&2; exit 2
fi
umask 077
cd "$out"

san="DNS:router,DNS:localhost,IP:127.0.0.1,IP:::1"
for h in "${hosts[@]}"; do
  if [[ "$h" =~ ^[0-9.]+$ || "$h" == *:* ]]; then san="$san,IP:$h"; else san="$san,DNS:$h"; fi
done

ec=(-newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes)
openssl req -x509 "${ec[@]}" -keyout ca.key -out ca.crt -days "$days" -subj "/CN=prior-ca" \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
leaf() {  # NAME SAN USAGE
  openssl req "${ec[@]}" -keyout "$1.key" -out "$1.csr" -subj "/CN=$1" 2>/dev/null
  printf 'basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=%s\nsubjectAltName=%s\n' \
    "$3" "$2" > "$1.ext"
  openssl x509 -req -in "$1.csr" -CA ca.crt -CAkey ca.key -CAcreateserial -out "$1.crt" -days "$days" \
    -extfile "$1.ext" 2>/dev/null
  rm -f "$1.csr" "$1.ext"
}
leaf router "$san" serverAuth
: > users.txt
for role in "${roles[@]}"; do
  leaf "$role" "DNS:$role" clientAuth
  password="$(openssl rand -hex 24)"
  printf '%s:%s\n' "$role" "$password" >> users.txt
  sed -e "s|@ROLE@|$role|g" -e "s|@PASSWORD@|$password|g" -e "s|/etc/prior/|$dir/|g" \
    "$here/secure/client.json5" > "$role.json5"
done
rm -f ca.srl
sed -e "s|/etc/prior/|$dir/|g" "$here/secure/router.json5" > router.json5
chmod 644 ca.crt router.crt ./*.crt router.json5
echo "make-secure.sh: wrote $out (read from $dir): ca.crt, router.json5 + router.{crt,key}, users.txt, and"\
     "${roles[*]/%/.json5} with their certificates; ca.key signs new ones: keep it elsewhere"
