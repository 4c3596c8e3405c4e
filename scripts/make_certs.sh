#!/usr/bin/env bash
# Certificates for mutual TLS between the mrr services and their router (see docs/security.md).
#   scripts/make_certs.sh DIR [ROUTER_HOST...]
# writes into DIR: ca.pem / ca-key.pem (a private certificate authority: keep ca-key.pem offline),
# router.pem / router-key.pem (the router's, valid for each ROUTER_HOST; default localhost and 127.0.0.1)
# and client.pem / client-key.pem (one client certificate the services share; make one per host with
# the same commands and another -subj for finer control). Valid 365 days; needs openssl.
set -euo pipefail
dir=${1:?usage: scripts/make_certs.sh DIR [ROUTER_HOST...]}
shift
hosts=("$@")
[ ${#hosts[@]} -gt 0 ] || hosts=(localhost 127.0.0.1)
san=""
for h in "${hosts[@]}"; do
  if [[ $h =~ ^[0-9.]+$ || $h == *:* ]]; then san+="IP:$h,"; else san+="DNS:$h,"; fi
done
san=${san%,}
mkdir -p "$dir"
cd "$dir"
umask 077
openssl req -x509 -newkey rsa:2048 -nodes -days 365 -subj "/CN=mrr-fdi CA" \
  -keyout ca-key.pem -out ca.pem 2>/dev/null
issue() {  # name, subject, extensions
  openssl req -newkey rsa:2048 -nodes -subj "$2" -keyout "$1-key.pem" -out "$1.csr" 2>/dev/null
  openssl x509 -req -in "$1.csr" -CA ca.pem -CAkey ca-key.pem -CAcreateserial -days 365 \
    -extfile <(printf '%s\n' "$3") -out "$1.pem" 2>/dev/null
  rm -f "$1.csr"
}
issue router "/CN=${hosts[0]}" "subjectAltName=$san
extendedKeyUsage=serverAuth"
issue client "/CN=mrr-client" "extendedKeyUsage=clientAuth"
rm -f ca.srl
echo "make_certs: wrote $(pwd)/{ca,router,client}.pem and their keys (router valid for ${hosts[*]})"
