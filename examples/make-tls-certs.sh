#!/usr/bin/env bash
# Make a small certificate authority and the certificates of examples/zenoh-tls*.json5 (needs openssl).
#
#   bash examples/make-tls-certs.sh [DIR]      # default DIR: tls-certs (relative to where you run it)
#
# DIR/ca.pem        the site's CA: every process trusts it (root_ca_certificate)
# DIR/unit.pem      the unit's server certificate (CN unit-1; valid for localhost and 127.0.0.1)
# DIR/supervisor.pem, DIR/observer.pem   client certificates (CN = the name the unit's ACL matches)
# DIR/*.key         their private keys (0600). Keep DIR out of version control; ca.key signs new certificates.
set -euo pipefail
dir="${1:-tls-certs}"
days="${DAYS:-825}"
mkdir -p "$dir"
chmod 700 "$dir"
umask 077
cd "$dir"
openssl req -x509 -newkey rsa:2048 -nodes -keyout ca.key -out ca.pem -days "$days" -subj "/CN=modal-pid site CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
issue() {   # issue NAME CN EXTENSIONS
    openssl req -newkey rsa:2048 -nodes -keyout "$1.key" -out "$1.csr" -subj "/CN=$2" 2>/dev/null
    printf '%s\n' "$3" > "$1.ext"
    openssl x509 -req -in "$1.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -out "$1.pem" -days "$days" \
        -extfile "$1.ext" 2>/dev/null
    rm -f "$1.csr" "$1.ext"
}
issue unit unit-1 "subjectAltName=DNS:localhost,IP:127.0.0.1
extendedKeyUsage=serverAuth,clientAuth"
issue supervisor supervisor "subjectAltName=DNS:supervisor
extendedKeyUsage=clientAuth"
issue observer observer "subjectAltName=DNS:observer
extendedKeyUsage=clientAuth"
chmod 644 ./*.pem
echo "wrote $(pwd)/{ca,unit,supervisor,observer}.{pem,key}" >&2
