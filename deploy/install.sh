#!/usr/bin/env bash
# Install geoavoid-mav as a systemd service (docs/deploy.md).
#
#   sudo deploy/install.sh                       # onto this machine (again: upgrade in place)
#   deploy/install.sh --destdir /tmp/root        # into a staging root: touches nothing else
#   sudo deploy/install.sh --uninstall [--purge] # remove it again
#
# Lays out (all under DESTDIR when given):
#   PREFIX/venv                          a virtualenv with the project installed (PREFIX=/opt/geoavoid)
#   PREFIX/share/doc/deploy.md           the operator notes the unit's Documentation= points at
#   /etc/geoavoid/service.yaml           from configs/service.yaml with lockstep_answer: false
#                                        (a vehicle, not the lockstep SITL); never overwritten
#   /var/lib/geoavoid                    persisted GA_* parameters (StateDirectory=)
#   /var/log/geoavoid                    flight records service.tlog (LogsDirectory=)
#   /etc/systemd/system/geoavoid-mav.service
# and, only without DESTDIR: the system user and group `geoavoid`, `systemctl enable` and,
# when systemd is running (not in an image build), `systemctl daemon-reload`. With DESTDIR set (option or environment) no user is created and
# systemctl is never called; the venv's scripts then point into DESTDIR, so a staged tree is
# for inspection or testing, not for copying onto a target (run the script there instead).
#
# Idempotent: a second run upgrades the venv's copy of the project, rewrites the unit, leaves
# the configuration alone and restarts the service if it was running (try-restart), so an
# upgrade takes effect at once; a stopped service stays stopped.
#
# --uninstall stops and disables the unit and removes it and PREFIX (the venv, the docs);
# the configuration, the persisted parameters and the flight logs stay unless --purge.
#
# Options:
#   --destdir DIR     staging root (default: $DESTDIR, else none)
#   --prefix DIR      install prefix (default /opt/geoavoid); the unit's ExecStart follows it
#   --python PY       interpreter for the venv, Python >= 3.11 (default python3)
#   --source DIR|WHL  what to pip-install (default: this repository)
#   --pip-args ARGS   extra pip arguments, e.g. "--no-index --find-links /srv/wheels"
#   --enable-now      also start the service (without DESTDIR only)
#   --uninstall       remove the unit and PREFIX instead of installing
#   --purge           with --uninstall: also /etc/geoavoid, /var/lib/geoavoid, /var/log/geoavoid
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/.." && pwd)"

destdir="${DESTDIR:-}"
prefix="/opt/geoavoid"
python="python3"
source_path="$repo"
pip_args=""
enable_now=0
uninstall=0
purge=0

die() { echo "install.sh: $*" >&2; exit 2; }

while [ $# -gt 0 ]; do
    case "$1" in
        --destdir) [ $# -ge 2 ] || die "--destdir needs a directory"; destdir="$2"; shift 2 ;;
        --prefix) [ $# -ge 2 ] || die "--prefix needs a directory"; prefix="$2"; shift 2 ;;
        --python) [ $# -ge 2 ] || die "--python needs an interpreter"; python="$2"; shift 2 ;;
        --source) [ $# -ge 2 ] || die "--source needs a path"; source_path="$2"; shift 2 ;;
        --pip-args) [ $# -ge 2 ] || die "--pip-args needs a value"; pip_args="$2"; shift 2 ;;
        --enable-now) enable_now=1; shift ;;
        --uninstall) uninstall=1; shift ;;
        --purge) purge=1; shift ;;
        -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d' | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) die "unknown option '$1' (see --help)" ;;
    esac
done

case "$prefix" in
    /*) ;;
    *) die "--prefix: '$prefix' must be an absolute path" ;;
esac
if [ -n "$destdir" ]; then
    case "$destdir" in
        /*) ;;
        *) destdir="$(pwd)/$destdir" ;;
    esac
    destdir="${destdir%/}"
fi
[ "$purge" -eq 0 ] || [ "$uninstall" -eq 1 ] || die "--purge: only with --uninstall"
[ -e "$source_path" ] || die "--source: '$source_path' does not exist"
[ -f "$repo/configs/service.yaml" ] || die "configs/service.yaml missing under $repo"
[ -f "$here/geoavoid-mav.service" ] || die "deploy/geoavoid-mav.service missing"
command -v "$python" >/dev/null 2>&1 || die "--python: '$python' not found"
"$python" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' \
    || die "--python: '$python' is older than Python 3.11"
if [ -z "$destdir" ] && [ "$(id -u)" -ne 0 ]; then
    die "installing onto this machine needs root (or use --destdir for a staging root)"
fi

root="$destdir"
venv="$root$prefix/venv"
etc_dir="$root/etc/geoavoid"
state_dir="$root/var/lib/geoavoid"
log_dir="$root/var/log/geoavoid"
unit_dir="$root/etc/systemd/system"
doc_dir="$root$prefix/share/doc"

say() { echo "install.sh: $*"; }

if [ "$uninstall" -eq 1 ]; then
    if [ -z "$destdir" ] && [ -d /run/systemd/system ]; then
        systemctl disable --now geoavoid-mav.service 2>/dev/null || true
    elif [ -z "$destdir" ]; then
        systemctl disable geoavoid-mav.service 2>/dev/null || true
    fi
    rm -f "$unit_dir/geoavoid-mav.service"
    rm -rf "$root$prefix"
    say "removed $unit_dir/geoavoid-mav.service and $root$prefix"
    if [ -z "$destdir" ] && [ -d /run/systemd/system ]; then
        systemctl daemon-reload
    fi
    if [ "$purge" -eq 1 ]; then
        rm -rf "$etc_dir" "$state_dir" "$log_dir"
        say "purged $etc_dir $state_dir $log_dir"
    else
        say "kept $etc_dir, $state_dir and $log_dir (--purge removes them)"
    fi
    say "done"
    exit 0
fi

# 1. The user first, so the directories below can be handed to it.
if [ -z "$destdir" ]; then
    if ! id -u geoavoid >/dev/null 2>&1; then
        nologin="$(command -v nologin || echo /usr/sbin/nologin)"
        useradd --system --user-group --home-dir /var/lib/geoavoid --no-create-home \
            --shell "$nologin" --comment "geoavoid-mav service" geoavoid
        say "created system user geoavoid"
    fi
    if getent group dialout >/dev/null 2>&1; then
        usermod -a -G dialout geoavoid
    fi
else
    say "DESTDIR=$destdir: not creating the geoavoid user, not calling systemctl"
fi

# 2. The venv with the project.
install -d -m 0755 "$root$prefix" "$doc_dir"
if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv"
    say "created venv $venv"
fi
# shellcheck disable=SC2086  # pip_args is a list of words on purpose
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade $pip_args "$source_path"
[ -x "$venv/bin/geoavoid" ] || die "the venv has no geoavoid script after pip install"
install -m 0644 "$repo/docs/deploy.md" "$doc_dir/deploy.md" 2>/dev/null || true

# 3. Configuration: the operator's copy wins.
install -d -m 0755 "$etc_dir"
if [ -e "$etc_dir/service.yaml" ]; then
    say "kept existing $etc_dir/service.yaml"
else
    # A vehicle does not lockstep: GA_PHASE at GA_TLM_HZ, not per position (the telemetry budget).
    sed -e 's/^lockstep_answer: true/lockstep_answer: false/' "$repo/configs/service.yaml" \
        >"$etc_dir/service.yaml"
    chmod 0644 "$etc_dir/service.yaml"
    grep -q '^lockstep_answer: false' "$etc_dir/service.yaml" \
        || die "configs/service.yaml: no 'lockstep_answer: true' line to turn off"
    say "installed $etc_dir/service.yaml"
fi

# 4. State directory (systemd's StateDirectory= would create it too; this makes it visible).
install -d -m 0750 "$state_dir" "$log_dir"
if [ -z "$destdir" ]; then
    chown geoavoid:geoavoid "$state_dir" "$log_dir"
fi

# 5. The unit, with ExecStart following the prefix.
install -d -m 0755 "$unit_dir"
unit_tmp="$(mktemp)"
trap 'rm -f "$unit_tmp"' EXIT
sed -e "s#/opt/geoavoid/#$prefix/#g" "$here/geoavoid-mav.service" >"$unit_tmp"
install -m 0644 "$unit_tmp" "$unit_dir/geoavoid-mav.service"
say "installed $unit_dir/geoavoid-mav.service"

if [ -z "$destdir" ]; then
    # `enable` only makes symlinks, so it works in an image build (chroot) too; reloading and
    # starting need a running systemd (sd_booted: /run/systemd/system exists).
    systemctl enable geoavoid-mav.service
    if [ -d /run/systemd/system ]; then
        systemctl daemon-reload
        if systemctl is-active --quiet geoavoid-mav.service; then
            systemctl try-restart geoavoid-mav.service  # the upgrade takes effect now
            say "restarted geoavoid-mav.service"
        elif [ "$enable_now" -eq 1 ]; then
            systemctl start geoavoid-mav.service
        else
            say "start it with: systemctl start geoavoid-mav.service"
        fi
    else
        say "systemd is not running here (image build?): enabled, not started"
    fi
fi
say "done"
