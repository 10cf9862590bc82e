#!/usr/bin/env bash
# make-certs.sh OUTDIR [NAMES...]: everything the secure wallsim profile needs, in OUTDIR.
#
#   ca.pem, ca.key               a private certificate authority (the key can be deleted once
#                                every certificate is made; keep it to add clients later)
#   router.pem, router.key       the router's certificate: CN router, SAN DNS:router,
#                                DNS:localhost, IP:127.0.0.1
#   NAME.pem, NAME.key           one client certificate per name (CN NAME)
#   credentials.txt              user:password, one line per name (random passwords)
#   router.json5                 the router's Zenoh config: TLS + mTLS, usrpwd, access control
#   NAME.json5                   each client's Zenoh config: client mode, tls/router:7447
#
# NAMES default to: server viewer robot1 robot2. "server" and "viewer" are those roles; any
# other name is a robot, and its name is its robot id (wallsim robot --id NAME).
#
# Paths inside the configs are absolute paths in OUTDIR. When the processes see the files
# elsewhere (a compose volume), set WALLSIM_SECURE_DIR to that directory:
#   WALLSIM_SECURE_DIR=/secure docker/secure/make-certs.sh docker/secure/out
# WALLSIM_PREFIX (default wallsim) is the key prefix the access control is written for.
# Running it again replaces everything in OUTDIR (a new CA, new passwords).
set -euo pipefail

usage() {
    echo "usage: $0 OUTDIR [NAMES...]   (default names: server viewer robot1 robot2)" >&2
    exit 2
}
die() { echo "error: $*" >&2; exit 1; }

[[ $# -ge 1 && $1 != -* ]] || usage
command -v openssl >/dev/null || die "openssl is not installed (apt-get install openssl)"

OUTDIR=$1
shift
NAMES=("$@")
[[ ${#NAMES[@]} -gt 0 ]] || NAMES=(server viewer robot1 robot2)
P=${WALLSIM_PREFIX:-wallsim}
[[ $P =~ ^[A-Za-z0-9_.-]+(/[A-Za-z0-9_.-]+)*$ ]] || die "invalid WALLSIM_PREFIX '$P'"

declare -A unique=()
for name in "${NAMES[@]}"; do
    [[ $name =~ ^[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}$ ]] \
        || die "invalid name '$name' (letters, digits, '_', '-', '.'; at most 64)"
    case $name in
        router|ca|credentials|spawn|delete|move) die "'$name' is a reserved name" ;;
    esac
    [[ -z ${unique[$name]:-} ]] || die "'$name' is given twice"
    unique[$name]=1
done
ROBOTS=()
for name in "${NAMES[@]}"; do
    [[ $name == server || $name == viewer ]] || ROBOTS+=("$name")
done

mkdir -p -- "$OUTDIR"
OUT=$(cd -- "$OUTDIR" && pwd -P)
SEEN=${WALLSIM_SECURE_DIR:-$OUT}   # where the processes will find the files
SEEN=${SEEN%/}
[[ $SEEN == /* ]] || die "WALLSIM_SECURE_DIR must be an absolute path, got '$SEEN'"
[[ $SEEN != *[\"\\]* ]] || die "the directory '$SEEN' has a quote or a backslash"

work=$(mktemp -d)
trap 'rm -rf -- "$work"' EXIT
umask 077  # keys, passwords and configs: owner only; certificates are chmod 644 below

cat >"$work/openssl.cnf" <<'EOF'
[req]
distinguished_name = dn
prompt = no
[dn]
[ca]
basicConstraints = critical, CA:TRUE, pathlen:0
keyUsage = critical, keyCertSign, cRLSign
subjectKeyIdentifier = hash
[router]
basicConstraints = critical, CA:FALSE
keyUsage = critical, digitalSignature, keyEncipherment
extendedKeyUsage = serverAuth
subjectAltName = DNS:router, DNS:localhost, IP:127.0.0.1
subjectKeyIdentifier = hash
authorityKeyIdentifier = keyid
[client]
basicConstraints = critical, CA:FALSE
keyUsage = critical, digitalSignature, keyEncipherment
extendedKeyUsage = clientAuth
subjectKeyIdentifier = hash
authorityKeyIdentifier = keyid
EOF

new_key() {  # an EC P-256 key in PKCS#8 PEM, mode 600
    openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null
    chmod 600 "$1"
}
serial() { echo "0x$(openssl rand -hex 16)"; }

# the certificate authority
new_key "$OUT/ca.key"
openssl req -new -x509 -config "$work/openssl.cnf" -extensions ca -key "$OUT/ca.key" \
    -subj "/CN=wallsim-ca" -days 3650 -sha256 -set_serial "$(serial)" -out "$OUT/ca.pem"
chmod 644 "$OUT/ca.pem"

sign() {  # sign NAME PROFILE: NAME.key, NAME.pem (CN NAME), signed by the CA
    local name=$1 profile=$2
    new_key "$OUT/$name.key"
    openssl req -new -config "$work/openssl.cnf" -key "$OUT/$name.key" -subj "/CN=$name" \
        -out "$work/$name.csr"
    openssl x509 -req -in "$work/$name.csr" -CA "$OUT/ca.pem" -CAkey "$OUT/ca.key" \
        -set_serial "$(serial)" -days 825 -sha256 -extfile "$work/openssl.cnf" \
        -extensions "$profile" -out "$OUT/$name.pem" 2>/dev/null
    chmod 644 "$OUT/$name.pem"
}
sign router router
for name in "${NAMES[@]}"; do
    sign "$name" client
done

# the password dictionary
declare -A password=()
: >"$OUT/credentials.txt"
for name in "${NAMES[@]}"; do
    password[$name]=$(openssl rand -hex 24)
    printf '%s:%s\n' "$name" "${password[$name]}" >>"$OUT/credentials.txt"
done
chmod 600 "$OUT/credentials.txt"

# ---------------------------------------------------------------------- access control
# The router checks every message on every client's link, in one of two flows: "ingress" is
# what a client sends into the router, "egress" what the router sends out to a client. So a
# message needs an allow rule on each of the two links it crosses:
#   put        a robot's cmd_vel: ingress from the robot, egress to the server
#   query      ingress from the caller, egress to the queryable's owner
#   reply      ingress from the queryable's owner, egress to the caller
#   declare_*  ingress from the declaring client; and a publishing client only sends a put
#              when it knows of a matching subscriber, so each publisher also needs the
#              subscribers' declarations egress (declare_subscriber, egress), or it drops its
#              own puts.
# A key expression is allowed when it is INCLUDED in one of the rule's key expressions
# (a subscriber on wallsim/** passes a wallsim/** rule only). Every rule names one flow, so
# that allowing "query ingress" never allows "reply ingress" by accident. Everything not
# allowed is denied (default_permission deny), for clients that match no subject too.
rules=()
policies=()
rule() {  # rule ID FLOW MESSAGES KEYS...  (MESSAGES: comma-separated)
    local id=$1 flow=$2 messages="" keys="" m k
    for m in ${3//,/ }; do messages+="${messages:+, }\"$m\""; done
    shift 3
    for k in "$@"; do keys+="${keys:+, }\"$k\""; done
    rules+=("      { id: \"$id\", permission: \"allow\", flows: [\"$flow\"],
        messages: [$messages], key_exprs: [$keys] },")
}
policy() {  # policy SUBJECT RULE...
    local subject=$1 list="" r
    shift
    for r in "$@"; do list+="${list:+, }\"$r\""; done
    policies+=("      { subjects: [\"$subject\"], rules: [$list] },")
}

# The server: the only one that declares the queryables (and answers them), publishes the
# world (sonar, odom, collision, clock), hears cmd_vel and watches the robots' tokens.
QUERYABLES=("$P/map" "$P/robots/spawn" "$P/robots/delete" "$P/robots/move"
            "$P/server/status" "$P/server/stats" "$P/server/reset" "$P/robots/*/description"
            "$P/robots/*/spawn" "$P/robots/*/delete" "$P/robots/*/move" "$P/robots/*/faults")
rule server-declares-queryables ingress declare_queryable "${QUERYABLES[@]}"
rule server-gets-queries egress query "${QUERYABLES[@]}"
rule server-replies ingress reply "${QUERYABLES[@]}"
rule server-publishes ingress put \
    "$P/robots/*/sonar/*" "$P/robots/*/sonars" "$P/robots/*/odom" "$P/robots/*/collision" \
    "$P/robots/*/scan/*" "$P/clock"
rule server-sees-subscribers egress declare_subscriber "$P/**"
rule server-subscribes-cmd-vel ingress declare_subscriber "$P/robots/*/cmd_vel"
rule server-gets-cmd-vel egress put "$P/robots/*/cmd_vel"
rule server-watches-tokens ingress declare_liveliness_subscriber,liveliness_query \
    "$P/alive/robots/*"
rule server-gets-tokens egress liveliness_token "$P/alive/robots/*"
policy server server-declares-queryables server-gets-queries server-replies server-publishes \
    server-sees-subscribers server-subscribes-cmd-vel server-gets-cmd-vel \
    server-watches-tokens server-gets-tokens

# The viewer: reads everything, asks only the questions that change nothing (no spawn,
# delete, move or reset), publishes nothing, declares no queryable and no token.
READ_QUERIES=("$P/map" "$P/server/status" "$P/server/stats" "$P/robots/*/description")
rule viewer-subscribes ingress declare_subscriber "$P/**"
rule viewer-gets-samples egress put "$P/**"
rule viewer-asks ingress query "${READ_QUERIES[@]}"
rule viewer-gets-replies egress reply "${READ_QUERIES[@]}"
rule viewer-watches-tokens ingress declare_liveliness_subscriber,liveliness_query "$P/alive/**"
rule viewer-gets-tokens egress liveliness_token "$P/alive/**"
policy viewer viewer-subscribes viewer-gets-samples viewer-asks viewer-gets-replies \
    viewer-watches-tokens viewer-gets-tokens

# Each robot: publishes its own cmd_vel and state, hears its own sonars (each, and its scan
# P/robots/<id>/sonars), declares its own token, asks for its own description (whether its
# body is still there), and spawns, deletes and moves its own body only, on its own request keys
# (P/robots/<id>/spawn|delete|move: the server refuses a payload naming another id); it may
# read and set its own sensor faults (P/robots/<id>/faults), no one else's. The
# shared P/robots/spawn, delete and move carry the id in the payload, which an access
# control cannot read: they are denied to robots.
rule robot-sees-subscribers egress declare_subscriber "$P/**"
for id in "${ROBOTS[@]}"; do
    OWN=("$P/robots/$id/spawn" "$P/robots/$id/delete" "$P/robots/$id/move"
         "$P/robots/$id/description" "$P/robots/$id/faults")
    rule "$id-asks" ingress query "${OWN[@]}"
    rule "$id-gets-replies" egress reply "${OWN[@]}"
    rule "$id-publishes" ingress put "$P/robots/$id/cmd_vel" "$P/robots/$id/state"
    rule "$id-subscribes-sonars" ingress declare_subscriber "$P/robots/$id/sonar/*" \
        "$P/robots/$id/sonars" "$P/robots/$id/scan/*"
    rule "$id-gets-sonars" egress put "$P/robots/$id/sonar/*" "$P/robots/$id/sonars" \
        "$P/robots/$id/scan/*"
    rule "$id-token" ingress liveliness_token "$P/alive/robots/$id"
    policy "$id" "$id-asks" "$id-gets-replies" robot-sees-subscribers "$id-publishes" \
        "$id-subscribes-sonars" "$id-gets-sonars" "$id-token"
done

subjects=()
for name in "${NAMES[@]}"; do  # the password AND the certificate must both name it
    subjects+=("      { id: \"$name\", usernames: [\"$name\"], cert_common_names: [\"$name\"] },")
done

join() { local line; for line in "$@"; do printf '%s\n' "$line"; done; }

tls_files() {  # the TLS block of a config
    local role=$1
    if [[ $role == router ]]; then
        cat <<EOF
        listen_certificate: "$SEEN/router.pem",
        listen_private_key: "$SEEN/router.key",
EOF
    else
        cat <<EOF
        connect_certificate: "$SEEN/$role.pem",
        connect_private_key: "$SEEN/$role.key",
EOF
    fi
    cat <<EOF
        root_ca_certificate: "$SEEN/ca.pem",
        enable_mtls: true,
EOF
}

cat >"$OUT/router.json5" <<EOF
// The wallsim router: TLS with client certificates (mTLS), user/password authentication,
// and access control (default deny). Made by docker/secure/make-certs.sh.
{
  mode: "router",
  listen: { endpoints: ["tls/0.0.0.0:7447"] },
  scouting: { multicast: { enabled: false } },
  transport: {
    link: {
      tls: {
$(tls_files router)
      },
    },
    auth: {
      usrpwd: { dictionary_file: "$SEEN/credentials.txt" },
    },
  },
  access_control: {
    enabled: true,
    default_permission: "deny",
    rules: [
$(join "${rules[@]}")
    ],
    subjects: [
$(join "${subjects[@]}")
    ],
    policies: [
$(join "${policies[@]}")
    ],
  },
}
EOF

for name in "${NAMES[@]}"; do
    cat >"$OUT/$name.json5" <<EOF
// A wallsim client ("$name"): mTLS to the router, and its user/password.
// Made by docker/secure/make-certs.sh.
{
  mode: "client",
  connect: { endpoints: ["tls/router:7447"] },
  scouting: { multicast: { enabled: false } },
  transport: {
    link: {
      tls: {
$(tls_files "$name")
      },
    },
    auth: {
      usrpwd: { user: "$name", password: "${password[$name]}" },
    },
  },
}
EOF
done
chmod 600 "$OUT"/*.json5

echo "made in $OUT: ca.pem, router.{pem,key,json5}, credentials.txt, and for each of" \
     "${NAMES[*]}: NAME.{pem,key,json5}" >&2
