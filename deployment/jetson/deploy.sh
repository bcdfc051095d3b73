#!/usr/bin/env bash
# Install the deepflight onboard runner on a Jetson TX2 (JetPack 4.6) as a systemd service.
#
#   deploy.sh TARGET [--dry-run] [--start] [--wheels DIR] [--signing-key FILE]   over ssh, on TARGET
#   deploy.sh --local [--dry-run] [--start] [--wheels DIR] [--signing-key FILE]  here (as root)
#   deploy.sh --root DIR [--dry-run] [--signing-key FILE]                        into DIR, not /
#
# What it installs (paths under / or under --root DIR):
#   /opt/deepflight/src/       the packages that fly (common/, link/, onboard/, cli/onboard/ and
#                              the __init__.py above them), setup.py
#   /opt/deepflight/models/    dqn.ts, dqn_int8.ts, dqn.onnx (from --models, default ./models)
#   /opt/deepflight/venv/      python3 -m venv --system-site-packages (NVIDIA's torch, JetPack's
#                              OpenCV and TensorRT come from the system), pymavlink and pyserial
#   /opt/deepflight/bin/       deepflight (launcher), build_trt_engine.sh, onnx_float_input.py
#   /etc/deepflight/onboard.conf                  kept if present (the new one goes to .dist)
#   /etc/deepflight/signing.key                   with --signing-key FILE: the MAVLink 2 signing
#                              secret (64 hex characters), mode 0600, owned by the service user;
#                              its content is checked but never printed
#   /etc/systemd/system/deepflight-onboard.service
#   /var/log/deepflight/       the runner's JSON-lines flight log
# and the system user `deepflight` (groups dialout, video).
#
# --dry-run prints every step and does none. --root DIR writes the tree into DIR and prints,
# without running them, the steps that need the real system or the network (useradd,
# chown, pip install from the index, systemctl). TARGET mode stages the files here, copies
# them with rsync (or tar over ssh) and runs `deploy.sh --local` there with sudo.
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"

PREFIX=/opt/deepflight
ETC=/etc/deepflight
UNIT_DIR=/etc/systemd/system
UNIT=deepflight-onboard.service
LOG_DIR=/var/log/deepflight
SERVICE_USER=deepflight
REMOTE_STAGE=/tmp/deepflight-deploy

TARGET=""
LOCAL=0
ROOT=""
DRY_RUN=0
START=0
WHEELS=""
SIGNING_KEY=""
MODELS="$REPO/models"
PYTHON="${PYTHON:-python3}"

# What ships: these packages, each with its own modules (not its sub-packages, as setuptools'
# packages=) and the __init__.py (and __main__.py, for python -m) of every package above it. Nothing in them imports the
# simulator, the trainer, MAVSDK or Ray (tests/test_import_rules.py), and they are the runner's
# and onboard-check's whole import chain (tests/deployment).
PACKAGES=(
    deepflight/common
    deepflight/link
    deepflight/onboard
    deepflight/cli/onboard
)
SOURCES=()
for pkg in "${PACKAGES[@]}"; do
    dir="$pkg"
    while [[ $dir == */* ]]; do
        dir="${dir%/*}"
        for f in "$dir/__init__.py" "$dir/__main__.py"; do
            [[ ! -f $REPO/$f || " ${SOURCES[*]} " == *" $f "* ]] || SOURCES+=("$f")
        done
    done
    for f in "$REPO/$pkg"/*.py; do
        SOURCES+=("${f#"$REPO"/}")
    done
done
MODEL_FILES=(dqn.ts dqn_int8.ts dqn.onnx)
TOOLS=(build_trt_engine.sh onnx_float_input.py)
PIP_PACKAGES=(pymavlink pyserial)

usage() {
    sed -n '2,6p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'
    exit "${1:-2}"
}

die() {
    echo "deploy.sh: $*" >&2
    exit 1
}

while [[ $# -gt 0 ]]; do
    case "$1" in
        --dry-run) DRY_RUN=1 ;;
        --start) START=1 ;;
        --local) LOCAL=1 ;;
        --root)
            [[ $# -ge 2 ]] || die "--root needs a directory"
            ROOT="$2"
            shift
            ;;
        --models)
            [[ $# -ge 2 ]] || die "--models needs a directory"
            MODELS="$2"
            shift
            ;;
        --wheels)
            [[ $# -ge 2 ]] || die "--wheels needs a directory"
            WHEELS="$2"
            shift
            ;;
        --signing-key)
            [[ $# -ge 2 ]] || die "--signing-key needs a file"
            SIGNING_KEY="$2"
            shift
            ;;
        -h | --help) usage 0 ;;
        -*) die "unknown option $1 (see --help)" ;;
        *)
            [[ -z $TARGET ]] || die "one TARGET only (got $TARGET and $1)"
            TARGET="$1"
            ;;
    esac
    shift
done

modes=0
[[ -n $TARGET ]] && modes=$((modes + 1))
[[ -n $ROOT ]] && modes=$((modes + 1))
[[ $LOCAL == 1 ]] && modes=$((modes + 1))
[[ $modes == 1 ]] || die "give exactly one of TARGET (an ssh host), --local or --root DIR (see --help)"

# -- how steps run ------------------------------------------------------------------------
show() {
    # A command as a shell would read it.
    local out="" a
    for a in "$@"; do
        out+="$(printf '%q' "$a") "
    done
    printf '%s\n' "${out% }"
}

# A step on the files being installed: printed, and run unless --dry-run.
step() {
    printf '+ %s\n' "$(show "$@")"
    if [[ $DRY_RUN == 0 ]]; then
        "$@"
    fi
}

# A step on the real system or the network: under --root (or --dry-run) printed only.
system_step() {
    if [[ $DRY_RUN == 1 || -n $ROOT ]]; then
        printf '+ (would run) %s\n' "$(show "$@")"
    else
        printf '+ %s\n' "$(show "$@")"
        "$@"
    fi
}

# Write stdin to a file with a mode.
write_file() {
    local dest="$1" mode="$2" tmp
    printf '+ write %s (mode %s)\n' "$dest" "$mode"
    if [[ $DRY_RUN == 0 ]]; then
        tmp="$(mktemp)"
        cat >"$tmp"
        install -m "$mode" "$tmp" "$dest"
        rm -f "$tmp"
    else
        cat >/dev/null
    fi
}

# The signing key file: 64 hex characters (whitespace around them allowed). Its content is
# read only by grep, never echoed, so a failed check cannot print the secret.
check_signing_key() {
    [[ -z $SIGNING_KEY ]] && return 0
    [[ -f $SIGNING_KEY && -r $SIGNING_KEY ]] || die "--signing-key $SIGNING_KEY: not a readable file"
    tr -d '[:space:]' <"$SIGNING_KEY" | grep -Eqx '[0-9a-fA-F]{64}' ||
        die "--signing-key $SIGNING_KEY: must hold the 32-byte secret as 64 hexadecimal characters"
}

# Install the key with mode 0600 (created under umask 077: never readable by others, even briefly).
install_key() {
    local dest="$1" old_umask
    old_umask="$(umask)"
    umask 077
    step install -m 0600 "$SIGNING_KEY" "$dest"
    umask "$old_umask"
}

check_sources() {
    local f missing=()
    for f in "${SOURCES[@]}"; do
        [[ -f $REPO/$f ]] || missing+=("$REPO/$f")
    done
    for f in "${MODEL_FILES[@]}"; do
        [[ -f $MODELS/$f ]] || missing+=("$MODELS/$f")
    done
    for f in onboard.conf "$UNIT" setup.py "${TOOLS[@]}"; do
        [[ -f $HERE/$f ]] || missing+=("$HERE/$f")
    done
    if [[ ${#missing[@]} -gt 0 ]]; then
        die "missing ${missing[*]} (models: deepflight export, or --models DIR)"
    fi
    verify_models
}

# Every model file against the sha256 export.json lists for it (issue 30: a flipped bit loads
# and flies otherwise); the runner checks again on the aircraft before it arms.
verify_models() {
    local f want got
    [[ -f $MODELS/export.json ]] || die "$MODELS/export.json is missing: it lists each model's sha256 (deepflight export writes it)"
    for f in "${MODEL_FILES[@]}"; do
        want=$(python3 -c 'import json, sys
e = json.load(open(sys.argv[1])).get(sys.argv[2])
print(e.get("sha256", "") if isinstance(e, dict) else "")' "$MODELS/export.json" "$f") \
            || die "$MODELS/export.json is not readable"
        [[ -n $want ]] || die "$MODELS/$f is not listed with a sha256 in $MODELS/export.json: export it again"
        got=$(sha256sum "$MODELS/$f" | cut -d' ' -f1)
        [[ $got == "$want" ]] || die "$MODELS/$f: sha256 ${got:0:12}... differs from export.json's ${want:0:12}...: copy or export it again"
    done
}

# -- install into $DEST (/ or --root DIR) -------------------------------------------------
install_tree() {
    local DEST="${ROOT%/}" f site py_version
    check_sources
    check_signing_key
    echo "== deepflight onboard runner -> ${DEST:-/}"

    if ! id "$SERVICE_USER" >/dev/null 2>&1 || [[ -n $ROOT || $DRY_RUN == 1 ]]; then
        system_step useradd --system --user-group --home-dir "$PREFIX" --no-create-home \
            --shell /usr/sbin/nologin "$SERVICE_USER"
    fi
    system_step usermod --append --groups dialout,video "$SERVICE_USER"

    step install -d -m 0755 "$DEST$PREFIX" "$DEST$PREFIX/src" "$DEST$PREFIX/models" "$DEST$PREFIX/bin" \
        "$DEST$ETC" "$DEST$UNIT_DIR"
    step install -d -m 0750 "$DEST$LOG_DIR"
    system_step chown "$SERVICE_USER:$SERVICE_USER" "$DEST$LOG_DIR"

    # A fresh source tree: files of an older runner must not linger on the import path.
    step rm -rf "$DEST$PREFIX/src/deepflight"
    for f in "${SOURCES[@]}"; do
        step install -D -m 0644 "$REPO/$f" "$DEST$PREFIX/src/$f"
    done
    step install -m 0644 "$HERE/setup.py" "$DEST$PREFIX/src/setup.py"
    step install -m 0644 "$HERE/README.md" "$DEST$PREFIX/README.md"
    for f in "${MODEL_FILES[@]}"; do
        step install -m 0644 "$MODELS/$f" "$DEST$PREFIX/models/$f"
    done
    step install -m 0644 "$MODELS/export.json" "$DEST$PREFIX/models/export.json"  # the runner checks against it
    for f in "${TOOLS[@]}"; do
        step install -m 0755 "$HERE/$f" "$DEST$PREFIX/bin/$f"
    done

    # The environment: the system's Python 3.6 with its site-packages (NVIDIA's torch wheel,
    # JetPack's OpenCV with GStreamer, TensorRT's bindings), the runner's source on its path.
    py_version="$("$PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null)" ||
        die "no $PYTHON here"
    [[ $py_version == 3.6 ]] || echo "note: $PYTHON is Python $py_version (JetPack 4.6's is 3.6)"
    step "$PYTHON" -m venv --system-site-packages "$DEST$PREFIX/venv"
    if [[ $DRY_RUN == 0 ]]; then
        site="$("$DEST$PREFIX/venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
    else
        site="$DEST$PREFIX/venv/lib/python$py_version/site-packages"
    fi
    write_file "$site/deepflight.pth" 0644 <<<"$PREFIX/src"
    if [[ -n $WHEELS ]]; then
        system_step "$DEST$PREFIX/venv/bin/pip" install --no-index --find-links "$WHEELS" "${PIP_PACKAGES[@]}"
    else
        system_step "$DEST$PREFIX/venv/bin/pip" install "${PIP_PACKAGES[@]}"
    fi
    write_file "$DEST$PREFIX/bin/deepflight" 0755 <<EOF
#!/bin/sh
# The onboard runner in its environment: deepflight fly | onboard-check ...
exec $PREFIX/venv/bin/python -m deepflight.cli "\$@"
EOF

    # The configuration: an operator's edits survive a redeploy.
    if [[ -f $DEST$ETC/onboard.conf ]]; then
        echo "note: keeping $DEST$ETC/onboard.conf; the new default goes to onboard.conf.dist"
        step install -m 0640 "$HERE/onboard.conf" "$DEST$ETC/onboard.conf.dist"
    else
        step install -m 0640 "$HERE/onboard.conf" "$DEST$ETC/onboard.conf"
    fi
    system_step chgrp "$SERVICE_USER" "$DEST$ETC/onboard.conf"
    if [[ -n $SIGNING_KEY ]]; then
        install_key "$DEST$ETC/signing.key"
        system_step chown "$SERVICE_USER:$SERVICE_USER" "$DEST$ETC/signing.key"
        if ! grep -Eq '^[[:space:]]*signing_key[[:space:]]*=[[:space:]]*[^[:space:]]' "$DEST$ETC/onboard.conf" 2>/dev/null; then
            echo "note: set signing_key = $ETC/signing.key in [vehicle] of $ETC/onboard.conf to sign the link"
        fi
    fi
    step install -m 0644 "$HERE/$UNIT" "$DEST$UNIT_DIR/$UNIT"

    system_step systemctl daemon-reload
    system_step systemctl enable "$UNIT"
    if [[ $START == 1 ]]; then
        system_step systemctl restart "$UNIT"
    fi
    echo "== done. Check the aircraft: sudo -u $SERVICE_USER $PREFIX/bin/deepflight onboard-check"
    echo "   then: sudo systemctl start $UNIT; journalctl -u $UNIT -f"
}

# -- TARGET: stage here, copy, install there ----------------------------------------------
deploy_remote() {
    local stage f args=(--local)
    check_sources
    check_signing_key
    [[ $START == 1 ]] && args+=(--start)
    if [[ $DRY_RUN == 1 ]]; then
        stage="/tmp/deepflight-stage.XXXXXX"
    else
        stage="$(mktemp -d)"
        trap 'rm -rf "$stage"' EXIT
    fi
    echo "== staging the runner for $TARGET in $stage"
    for f in "${SOURCES[@]}"; do
        step install -D -m 0644 "$REPO/$f" "$stage/$f"
    done
    for f in "${MODEL_FILES[@]}" export.json; do
        step install -D -m 0644 "$MODELS/$f" "$stage/models/$f"
    done
    for f in deploy.sh onboard.conf "$UNIT" setup.py README.md "${TOOLS[@]}"; do
        step install -D -m 0644 "$HERE/$f" "$stage/deployment/jetson/$f"
    done
    if [[ -n $SIGNING_KEY ]]; then
        install_key "$stage/signing.key"
        args+=(--signing-key "$REMOTE_STAGE/signing.key")
    fi
    if [[ -n $WHEELS ]]; then
        step mkdir -p "$stage/wheels"
        step cp -r "$WHEELS/." "$stage/wheels/"
        args+=(--wheels "$REMOTE_STAGE/wheels")
    fi
    if command -v rsync >/dev/null 2>&1 || [[ $DRY_RUN == 1 ]]; then
        system_step rsync -a --delete "$stage/" "$TARGET:$REMOTE_STAGE/"
    else
        printf '+ %s\n' "tar -C $stage -cf - . | ssh $TARGET 'rm -rf $REMOTE_STAGE && mkdir -p $REMOTE_STAGE && tar -C $REMOTE_STAGE -xf -'"
        # shellcheck disable=SC2029  # REMOTE_STAGE is this script's constant, meant to expand here
        tar -C "$stage" -cf - . | ssh "$TARGET" "rm -rf $REMOTE_STAGE && mkdir -p $REMOTE_STAGE && tar -C $REMOTE_STAGE -xf -"
    fi
    system_step ssh -t "$TARGET" sudo bash "$REMOTE_STAGE/deployment/jetson/deploy.sh" "${args[@]}" \
        --models "$REMOTE_STAGE/models"
    if [[ -n $SIGNING_KEY ]]; then
        system_step ssh "$TARGET" rm -f "$REMOTE_STAGE/signing.key"  # the staged copy of the secret
    fi
}

if [[ -n $TARGET ]]; then
    deploy_remote
else
    if [[ -z $ROOT && $DRY_RUN == 0 && $(id -u) != 0 ]]; then
        die "--local installs into / and needs root (sudo), or use --root DIR"
    fi
    install_tree
fi
