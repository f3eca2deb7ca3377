#!/usr/bin/env bash
# Installs hestia-firmware as a systemd service on a Raspberry Pi companion.
#
#   sudo ./install.sh [--binary PATH] [--models DIR] [--config FILE]
#                     [--root DIR] [--dry-run] [--no-restart] [--force]
#
# Run as root on the Pi, from a directory holding a Pi build of `hestia-firmware` (or
# name it with --binary). What it does, each step safe to repeat:
#
#   1. checks the configuration that will be in effect with the NEW binary, before
#      anything is changed (an operator's /etc/hestia/hestia.toml when there is one);
#   2. creates the `hestia` system group and user if missing;
#   3. installs /usr/bin/hestia-firmware (atomically: a running service keeps its copy),
#      the models (*.onnx and their *.md cards) to /usr/share/hestia/models, the example
#      config to /usr/share/hestia/hestia.toml.example, and /etc/hestia/hestia.toml ONLY
#      IF ABSENT (an operator's config is never overwritten);
#   4. checks the installed config as the `hestia` user (so it can read it);
#      With them, the camera bridges (/usr/lib/hestia/hestia_realsense.py and
#      hestia_oakd.py, and hestia_bridge.py, which both import), their units
#      (hestia-realsense.service, hestia-oakd.service, installed but NOT enabled: enable
#      the one of the vehicle's camera) and the cameras' example configs
#      (/usr/share/hestia/d435i.toml.example, d455, oak-d);
#   5. installs /etc/systemd/system/hestia-firmware.service, `systemctl daemon-reload`,
#      enables and restarts the service. The service starts idle: it waits for a ground
#      station's MAV_CMD_MISSION_START, so this never starts a mission. It refuses to
#      restart while the journal says a mission is flying (unless --force).
#
# --root DIR installs into a staging root instead of / (tests, packaging): no user is
# created and systemctl is not run. --dry-run prints what would change and changes
# nothing (read-only checks still run).

set -euo pipefail

readonly UNIT_NAME=hestia-firmware.service
readonly SERVICE_USER=hestia
readonly SERVICE_GROUP=hestia
readonly STATE_DIR=/var/lib/hestia
readonly BIN_DEST=/usr/bin/hestia-firmware
readonly SHARE_DIR=/usr/share/hestia
readonly MODELS_DEST=/usr/share/hestia/models
readonly DOC_DIR=/usr/share/doc/hestia
readonly CONFIG_DIR=/etc/hestia
readonly CONFIG_DEST=/etc/hestia/hestia.toml
readonly UNIT_DEST=/etc/systemd/system/hestia-firmware.service
readonly BRIDGE_DIR=/usr/lib/hestia

SCRIPT_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
readonly SCRIPT_DIR

ROOT=""
DRY_RUN=0
NO_RESTART=0
FORCE=0
BINARY=""
MODELS_DIR=""
CONFIG_SRC="$SCRIPT_DIR/hestia.toml"
UNIT_SRC="$SCRIPT_DIR/$UNIT_NAME"
README_SRC="$SCRIPT_DIR/README.md"
# A camera bridge's file: beside this script in a bundle, else where the repository has it
# (firmware/bridges/...); empty when neither has it.
bridge_src() {
    local name=$1 sub=$2
    for b in "$SCRIPT_DIR/$name" "$SCRIPT_DIR/../firmware/bridges/$sub$name"; do
        if [ -f "$b" ]; then
            printf '%s\n' "$b"
            return
        fi
    done
}
BRIDGE_LIB_SRC=$(bridge_src hestia_bridge.py "")

info() { printf '==> %s\n' "$*"; }
note() { printf '    %s\n' "$*"; }
warn() { printf 'install.sh: warning: %s\n' "$*" >&2; }
die() {
    printf 'install.sh: error: %s\n' "$*" >&2
    exit 1
}

usage() {
    sed -n '2,/^$/{s/^# \{0,1\}//;p}' "${BASH_SOURCE[0]}"
    cat <<EOF
Options:
  --binary PATH   the hestia-firmware binary (default: ./hestia-firmware, else one
                  next to this script)
  --models DIR    directory of *.onnx models (default: ./models, else models/ next to
                  this script, else ../models from it: the repository's)
  --config FILE   the example config (default: hestia.toml next to this script)
  --root DIR      install under DIR instead of / (no useradd, no systemctl)
  --dry-run       print what would be done, change nothing
  --no-restart    install and enable, but leave the running service alone
  --force         restart even if a mission seems to be flying
  -h, --help      this text
EOF
}

while [ $# -gt 0 ]; do
    case "$1" in
        --binary) [ $# -ge 2 ] || die "--binary needs a path"; BINARY=$2; shift 2 ;;
        --binary=*) BINARY=${1#*=}; shift ;;
        --models) [ $# -ge 2 ] || die "--models needs a directory"; MODELS_DIR=$2; shift 2 ;;
        --models=*) MODELS_DIR=${1#*=}; shift ;;
        --config) [ $# -ge 2 ] || die "--config needs a file"; CONFIG_SRC=$2; shift 2 ;;
        --config=*) CONFIG_SRC=${1#*=}; shift ;;
        --root) [ $# -ge 2 ] || die "--root needs a directory"; ROOT=$2; shift 2 ;;
        --root=*) ROOT=${1#*=}; shift ;;
        --dry-run) DRY_RUN=1; shift ;;
        --no-restart) NO_RESTART=1; shift ;;
        --force) FORCE=1; shift ;;
        -h | --help) usage; exit 0 ;;
        *) usage >&2; die "unknown argument: $1" ;;
    esac
done

# Runs a command that changes the system, or only prints it with --dry-run.
run() {
    if [ "$DRY_RUN" -eq 1 ]; then
        printf '    [dry-run]'
        printf ' %q' "$@"
        printf '\n'
    else
        "$@"
    fi
}

# ---------------------------------------------------------------------------------------
# Where things come from and where they go.

if [ -n "$ROOT" ]; then
    case "$ROOT" in /*) ;; *) ROOT="$PWD/$ROOT" ;; esac
    ROOT=${ROOT%/}
    [ "$ROOT" != "" ] || die "--root / is the real system: leave --root out instead"
    if [ ! -d "$ROOT" ]; then
        [ "$DRY_RUN" -eq 1 ] || mkdir -p "$ROOT" || die "cannot create $ROOT"
    fi
fi
# $ROOT is "" for the real system: every destination is "$ROOT$PATH".

if [ -z "$ROOT" ] && [ "$(id -u)" -ne 0 ]; then
    if [ "$DRY_RUN" -eq 1 ]; then
        warn "not root: a real install needs sudo (dry run goes on)"
    else
        die "run as root (sudo $0 ...), or use --root DIR to stage an install"
    fi
fi

if [ -z "$BINARY" ]; then
    if [ -f "$PWD/hestia-firmware" ]; then
        BINARY="$PWD/hestia-firmware"
    elif [ -f "$SCRIPT_DIR/hestia-firmware" ]; then
        BINARY="$SCRIPT_DIR/hestia-firmware"
    else
        die "no ./hestia-firmware here or next to this script: give --binary PATH (a Pi build)"
    fi
fi
[ -f "$BINARY" ] || die "binary not found: $BINARY"
[ -x "$BINARY" ] || die "binary is not executable: $BINARY (chmod +x it)"
BINARY="$(cd "$(dirname "$BINARY")" && pwd)/$(basename "$BINARY")"

if [ -z "$MODELS_DIR" ]; then
    for d in "$PWD/models" "$SCRIPT_DIR/models" "$SCRIPT_DIR/../models"; do
        if compgen -G "$d/*.onnx" >/dev/null; then
            MODELS_DIR=$(cd "$d" && pwd)
            break
        fi
    done
fi
MODELS=()
if [ -n "$MODELS_DIR" ]; then
    [ -d "$MODELS_DIR" ] || die "models directory not found: $MODELS_DIR"
    while IFS= read -r -d '' m; do MODELS+=("$m"); done \
        < <(find "$MODELS_DIR" -maxdepth 1 -type f -name '*.onnx' -print0 | sort -z)
    [ ${#MODELS[@]} -gt 0 ] || die "no *.onnx models in $MODELS_DIR"
else
    warn "no models found (./models, $SCRIPT_DIR/models, $SCRIPT_DIR/../models): installing none; planner.model must point at one, or frontier flies"
fi

[ -f "$CONFIG_SRC" ] || die "example config not found: $CONFIG_SRC"
[ -f "$UNIT_SRC" ] || die "unit file not found: $UNIT_SRC"

info "hestia-firmware install${ROOT:+ into staging root $ROOT}"
[ "$DRY_RUN" -eq 0 ] || note "dry run: nothing will be changed"
note "binary:  $BINARY"
note "models:  ${MODELS_DIR:-(none)}"
note "config:  $CONFIG_SRC"
note "unit:    $UNIT_SRC"

# ---------------------------------------------------------------------------------------
# 1. The new binary must accept the config that will be in effect, before anything moves.

# Whether the binary runs on this machine (a Pi build does not run on an x86 host).
RUNNABLE=1
if ! version=$("$BINARY" --version 2>&1); then
    RUNNABLE=0
fi
if [ "$RUNNABLE" -eq 1 ]; then
    note "version: $version"
elif [ -n "$ROOT" ]; then
    warn "$BINARY does not run here (another architecture?): config checks skipped; the service checks its config at every start"
else
    die "$BINARY does not run on this machine: $version"
fi

EFFECTIVE_CONFIG="$CONFIG_SRC"
if [ -e "$ROOT$CONFIG_DEST" ]; then
    EFFECTIVE_CONFIG="$ROOT$CONFIG_DEST"
fi
if [ "$RUNNABLE" -eq 1 ]; then
    info "checking $EFFECTIVE_CONFIG with the new binary"
    if ! "$BINARY" --check-config "$EFFECTIVE_CONFIG"; then
        die "the new binary refuses $EFFECTIVE_CONFIG (the key is named above): fix it first; nothing was changed"
    fi
fi

# ---------------------------------------------------------------------------------------
# 2. The service user.

nologin_shell() {
    for s in /usr/sbin/nologin /sbin/nologin /bin/false; do
        if [ -x "$s" ]; then
            echo "$s"
            return
        fi
    done
    echo /bin/false
}

if [ -n "$ROOT" ]; then
    info "staging root: not creating user $SERVICE_USER (the target creates it)"
else
    info "service user $SERVICE_USER:$SERVICE_GROUP"
    if getent group "$SERVICE_GROUP" >/dev/null; then
        note "group $SERVICE_GROUP exists"
    else
        run groupadd --system "$SERVICE_GROUP"
    fi
    if getent passwd "$SERVICE_USER" >/dev/null; then
        note "user $SERVICE_USER exists"
    else
        run useradd --system --gid "$SERVICE_GROUP" --home-dir "$STATE_DIR" --no-create-home \
            --shell "$(nologin_shell)" --comment "Hestia onboard planner" "$SERVICE_USER"
    fi
fi

# ---------------------------------------------------------------------------------------
# 3. Files.

info "installing files"
run install -d -m 0755 "$ROOT/usr/bin" "$ROOT$MODELS_DEST" "$ROOT$DOC_DIR" \
    "$ROOT$CONFIG_DIR" "$ROOT/etc/systemd/system"

# Atomic replace: a new inode renamed over the old, so a running service keeps executing
# its own copy until it restarts, and a power cut leaves one binary or the other.
run install -m 0755 "$BINARY" "$ROOT$BIN_DEST.new"
run mv -f "$ROOT$BIN_DEST.new" "$ROOT$BIN_DEST"
note "$BIN_DEST"

for m in ${MODELS[@]+"${MODELS[@]}"}; do
    run install -m 0644 "$m" "$ROOT$MODELS_DEST/$(basename "$m")"
    note "$MODELS_DEST/$(basename "$m")"
    card="${m%.onnx}.md"
    if [ -f "$card" ]; then
        run install -m 0644 "$card" "$ROOT$MODELS_DEST/$(basename "$card")"
        note "$MODELS_DEST/$(basename "$card")"
    fi
done
if [ ${#MODELS[@]} -gt 0 ] && [ ! -f "$MODELS_DIR/hestia-default.onnx" ]; then
    warn "no hestia-default.onnx among the models: the example config's planner.model names it"
fi

run install -m 0644 "$CONFIG_SRC" "$ROOT$SHARE_DIR/hestia.toml.example"
note "$SHARE_DIR/hestia.toml.example"
if [ -f "$README_SRC" ]; then
    run install -m 0644 "$README_SRC" "$ROOT$DOC_DIR/README.md"
    note "$DOC_DIR/README.md"
fi

NEW_CONFIG=0
if [ -e "$ROOT$CONFIG_DEST" ]; then
    note "$CONFIG_DEST exists: kept as it is (never overwritten)"
    if ! cmp -s "$ROOT$CONFIG_DEST" "$CONFIG_SRC"; then
        note "  it differs from the example; compare: diff -u $CONFIG_DEST $SHARE_DIR/hestia.toml.example"
    fi
else
    NEW_CONFIG=1
    if [ -n "$ROOT" ]; then
        # The target's hestia group is unknown here: world-readable in the stage (it holds
        # no secrets); a package may tighten it to root:hestia 0640.
        run install -m 0644 "$CONFIG_SRC" "$ROOT$CONFIG_DEST"
    else
        # Readable by the service's group, writable by root only.
        run install -m 0640 -o root -g "$SERVICE_GROUP" "$CONFIG_SRC" "$ROOT$CONFIG_DEST"
    fi
    note "$CONFIG_DEST (new, from the example)"
fi

run install -m 0644 "$UNIT_SRC" "$ROOT$UNIT_DEST"
note "$UNIT_DEST"

# The camera bridges and their units: installed, not enabled (their SDKs are the
# operator's to install, deploy/README.md "A real depth camera"). Each imports
# hestia_bridge.py (the wire and the server), installed beside them.
if [ -n "$BRIDGE_LIB_SRC" ]; then
    run install -d -m 0755 "$ROOT$BRIDGE_DIR"
    run install -m 0644 "$BRIDGE_LIB_SRC" "$ROOT$BRIDGE_DIR/hestia_bridge.py"
    note "$BRIDGE_DIR/hestia_bridge.py"
fi
# script, its folder in the repository, its unit, its camera's example configs
for bridge in "hestia_realsense.py realsense/ hestia-realsense.service d435i d455" \
    "hestia_oakd.py oakd/ hestia-oakd.service oak-d"; do
    read -r script sub unit examples <<<"$bridge"
    src=$(bridge_src "$script" "$sub")
    if [ -z "$src" ] || [ -z "$BRIDGE_LIB_SRC" ] || [ ! -f "$SCRIPT_DIR/$unit" ]; then
        warn "no $script, hestia_bridge.py or $unit here: ${unit%.service} is not installed"
        continue
    fi
    run install -m 0755 "$src" "$ROOT$BRIDGE_DIR/$script"
    note "$BRIDGE_DIR/$script"
    run install -m 0644 "$SCRIPT_DIR/$unit" "$ROOT/etc/systemd/system/$unit"
    note "/etc/systemd/system/$unit (not enabled: systemctl enable --now $unit on a vehicle with its camera)"
    for example in $examples; do
        if [ -f "$SCRIPT_DIR/$example.toml" ]; then
            run install -m 0644 "$SCRIPT_DIR/$example.toml" "$ROOT$SHARE_DIR/$example.toml.example"
            note "$SHARE_DIR/$example.toml.example"
        fi
    done
done

# ---------------------------------------------------------------------------------------
# 4. The installed config, as the service will read it.

if [ "$DRY_RUN" -eq 1 ]; then
    note "[dry-run] would check $CONFIG_DEST with $BIN_DEST${ROOT:+ (staged)}"
elif [ "$RUNNABLE" -eq 1 ]; then
    info "checking the installed config"
    if [ -z "$ROOT" ] && command -v runuser >/dev/null; then
        check=(runuser -u "$SERVICE_USER" -- "$BIN_DEST" --check-config "$CONFIG_DEST")
    elif [ -z "$ROOT" ]; then
        warn "no runuser: checking as root, not as $SERVICE_USER (file permissions unchecked)"
        check=("$BIN_DEST" --check-config "$CONFIG_DEST")
    else
        check=("$ROOT$BIN_DEST" --check-config "$ROOT$CONFIG_DEST")
    fi
    if ! "${check[@]}"; then
        die "$CONFIG_DEST is refused (the key is named above): fix it, then rerun; the service was not restarted"
    fi
fi

# ---------------------------------------------------------------------------------------
# 5. systemd.

# Whether the journal says a mission is flying now (best effort: the last of the
# service's start / end / status lines).
mission_flying() {
    command -v journalctl >/dev/null || return 1
    local last
    last=$(journalctl -u "$UNIT_NAME" -n 300 -o cat --no-pager 2>/dev/null |
        grep -oE 'idle: waiting|mission starting|mission over|status: (idle|flying)|HESTIA_RESULT|shutdown' |
        tail -n 1) || true
    [ "$last" = "mission starting" ] || [ "$last" = "status: flying" ]
}

if [ -n "$ROOT" ]; then
    info "staging root: systemctl skipped; on the target run: systemctl daemon-reload && systemctl enable --now $UNIT_NAME"
elif [ ! -d /run/systemd/system ]; then
    warn "systemd is not running here: service not enabled or started"
else
    info "systemd"
    run systemctl daemon-reload
    run systemctl enable "$UNIT_NAME"
    if [ "$NO_RESTART" -eq 1 ]; then
        note "--no-restart: the service keeps running what it runs; the new files take effect at its next start"
    elif systemctl is-active --quiet "$UNIT_NAME" && mission_flying && [ "$FORCE" -eq 0 ]; then
        warn "the journal says a mission is flying: NOT restarting (a restart would stop it and leave the vehicle holding)"
        warn "the new files are installed; restart after landing: systemctl restart $UNIT_NAME (or rerun with --force)"
        exit 3
    else
        run systemctl restart "$UNIT_NAME"
        if [ "$DRY_RUN" -eq 0 ]; then
            sleep 1
            if systemctl is-active --quiet "$UNIT_NAME"; then
                note "$UNIT_NAME is running (idle until a ground station's MISSION_START)"
            else
                warn "$UNIT_NAME is not running: journalctl -u $UNIT_NAME -n 50"
                exit 1
            fi
        fi
    fi
fi

info "done"
[ "$DRY_RUN" -eq 0 ] || note "(dry run: nothing was changed)"
if [ "$NEW_CONFIG" -eq 1 ]; then
    note "edit $CONFIG_DEST for this vehicle first: grep -n VEHICLE $CONFIG_DEST"
fi
note "logs: journalctl -u hestia-firmware -f"
note "state: $STATE_DIR (models/ = MAVLink FTP uploads, active/ = the model store)"
