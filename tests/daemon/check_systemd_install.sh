#!/bin/bash
# Checks what `cmake --install` puts in place for systemd (ctest runs it):
#   check_systemd_install.sh install <build dir> <work dir> <configured bindir>
#     installs the "systemd" component under a temporary prefix and checks that the units, the
#     sysusers.d file and the udev rules land where systemd, systemd-sysusers and udev look,
#     with the settings the daemon relies on, and that the udev rules are well formed.
#   check_systemd_install.sh verify <build dir> <work dir> <configured bindir>
#     `systemd-analyze verify` on the installed units (any message is a failure: verify exits 0
#     on unknown keys and unparsable values), and `systemd-sysusers --dry-run` on the sysusers
#     file. Exits 77 (ctest: skipped) when systemd-analyze is not installed.
#   check_systemd_install.sh security <build dir> <work dir> <configured bindir> <generator> <source dir>
#     for each configuration (the robot's, the simulator's, remote devices and listeners, a host
#     name, an unreadable file): r2dlidard-generator's drop-in beside the installed unit, its
#     families checked, `systemd-analyze security --offline=yes` at most 1.2 and `systemd-analyze
#     verify` silent on the unit with it. Exits 77 when systemd-analyze is not installed.
set -u
mode=$1 build=$2 work=$3 bindir=$4

failures=0
fail() { echo "FAIL: $*"; failures=$((failures + 1)); }

rm -rf "$work"
mkdir -p "$work"
prefix="$work/prefix"
if ! "${CMAKE:-cmake}" --install "$build" --prefix "$prefix" --component systemd >"$work/install.log" 2>&1; then
    cat "$work/install.log"
    echo "FAIL: cmake --install"
    exit 1
fi
service="$prefix/lib/systemd/system/r2dlidard.service"
socket="$prefix/lib/systemd/system/r2dlidard.socket"
sysusers="$prefix/lib/sysusers.d/r2dlidard.conf"
rules="$prefix/lib/udev/rules.d/60-r2dlidard.rules"
config="$prefix/etc/r2dlidard/r2dlidard.toml"

# has FILE LINE: the exact line (a setting) is in the file.
has() { grep -qxF -- "$2" "$1" || fail "$(basename "$1") lacks the line: $2"; }
lacks() { ! grep -qE -- "$2" "$1" || fail "$(basename "$1") must not match: $2"; }

if [ "$mode" = install ]; then
    for f in "$service" "$socket" "$sysusers" "$rules" "$config"; do
        [ -f "$f" ] || fail "not installed: ${f#"$prefix"/}"
    done
    [ $failures -eq 0 ] || exit 1
    [ ! -e "$prefix/lib/udev/rules.d/99-r2dlidar.rules" ] || fail "the old 99-r2dlidar.rules is still installed"

    has "$service" "Type=notify"
    has "$service" "ExecStart=$bindir/r2dlidard --config %E/r2dlidard/r2dlidard.toml"
    has "$service" 'ExecReload=/bin/kill -HUP $MAINPID'
    has "$service" "WatchdogSec=10s"
    has "$service" "Restart=on-failure"
    has "$service" "User=r2dlidard"
    has "$service" "Group=r2dlidard"
    has "$service" "SupplementaryGroups=dialout"
    has "$service" "RuntimeDirectory=r2dlidard"
    has "$service" "StateDirectory=r2dlidard"
    has "$service" "ConfigurationDirectory=r2dlidard"
    has "$service" "DevicePolicy=closed"
    has "$service" "DeviceAllow=char-ttyACM rw"
    has "$service" "DeviceAllow=char-ttyUSB rw"
    lacks "$service" "^PrivateDevices="
    for s in ProtectSystem=strict ProtectHome=yes PrivateTmp=yes NoNewPrivileges=yes ProtectKernelTunables=yes \
             ProtectKernelModules=yes ProtectKernelLogs=yes ProtectControlGroups=yes RestrictNamespaces=yes \
             LockPersonality=yes MemoryDenyWriteExecute=yes RestrictRealtime=yes SystemCallArchitectures=native \
             CapabilityBoundingSet=; do
        has "$service" "$s"
    done
    for s in PrivateMounts=yes ProtectProc=invisible ProcSubset=pid PrivateUsers=yes IPAddressDeny=any \
             "RestrictAddressFamilies=AF_UNIX AF_NETLINK"; do
        has "$service" "$s"
    done
    has "$service" "WantedBy=multi-user.target"
    lacks "$service" "@[A-Z_]+@"  # configure_file substituted everything

    has "$socket" "ListenStream=/run/r2dlidard.sock"
    has "$socket" "FileDescriptorName=control"
    has "$socket" "SocketMode=0660"
    has "$socket" "SocketGroup=r2dlidard"
    has "$socket" "WantedBy=sockets.target"

    grep -qE '^u[[:space:]]+r2dlidard[[:space:]]' "$sysusers" || fail "sysusers: no 'u r2dlidard' line"

    # udev: join continuation lines, then every rule must be KEY[{attr}] OP "value" pairs.
    joined=$(sed -e ':a' -e '/\\$/N; s/\\\n//; ta' "$rules" | grep -vE '^[[:space:]]*(#|$)')
    pair='[A-Z_]+(\{[^}]+\})?(==|!=|=|\+=|-=|:=)"[^"]*"'
    while IFS= read -r line; do
        echo "$line" | grep -qE "^[[:space:]]*$pair([[:space:]]*,[[:space:]]*$pair)*[[:space:]]*\$" ||
            fail "udev rule not well formed: $line"
    done <<<"$joined"
    for link in r2dlidard/lidar r2dlidard/ptu; do
        rule=$(echo "$joined" | grep -F "SYMLINK+=\"$link\"") || { fail "no rule makes /dev/$link"; continue; }
        for want in 'SUBSYSTEM=="tty"' 'TAG+="systemd"' 'ENV{ID_MM_DEVICE_IGNORE}="1"' 'GROUP="dialout"' 'MODE="0660"'; do
            echo "$rule" | grep -qF "$want" || fail "the /dev/$link rule lacks $want"
        done
    done
    echo "$joined" | grep -F 'SYMLINK+="r2dlidard/lidar"' | grep -qF 'ATTRS{idVendor}=="15d1"' ||
        fail "the lidar rule does not match the Hokuyo's vendor id 15d1"
    lacks "$rules" 'MODE="0666"'

    # The configuration: the robot's file (its control socket is the socket unit's), and a
    # reinstall keeps an edited one, putting the shipped default beside it.
    has "$config" '[lidar]'
    grep -qE '^socket = "/run/r2dlidard.sock"' "$config" || fail "r2dlidard.toml: not the robot's control socket"
    echo '# edited by the operator' >>"$config"
    if ! "${CMAKE:-cmake}" --install "$build" --prefix "$prefix" --component systemd >"$work/reinstall.log" 2>&1; then
        cat "$work/reinstall.log"
        fail "cmake --install (again)"
    fi
    has "$config" '# edited by the operator'
    [ -f "$config.default" ] || fail "a reinstall did not put r2dlidard.toml.default beside the kept file"
    grep -q '# edited by the operator' "$config.default" 2>/dev/null && fail "r2dlidard.toml.default is not the shipped file"
elif [ "$mode" = verify ]; then
    if ! command -v systemd-analyze >/dev/null 2>&1; then
        echo "systemd-analyze not installed: skipping the unit verification"
        exit 77
    fi
    # verify insists that ExecStart= exists; the daemon is not installed by this component, so
    # a copy of the service points at a stub in its place. Everything else is verified as is.
    v="$work/verify"
    mkdir -p "$v"
    printf '#!/bin/sh\nexit 0\n' >"$v/r2dlidard"
    chmod +x "$v/r2dlidard"
    sed "s|^ExecStart=$bindir/r2dlidard |ExecStart=$v/r2dlidard |" "$service" >"$v/r2dlidard.service"
    grep -q "^ExecStart=$v/r2dlidard " "$v/r2dlidard.service" || fail "could not point ExecStart= at the stub"
    cp "$socket" "$v/r2dlidard.socket"
    out=$(cd "$v" && systemd-analyze verify --man=no --generators=no ./r2dlidard.service ./r2dlidard.socket 2>&1)
    rc=$?
    if [ $rc -ne 0 ] || [ -n "$out" ]; then
        echo "$out"
        fail "systemd-analyze verify (exit $rc)"
    fi
    if command -v systemd-sysusers >/dev/null 2>&1; then
        mkdir -p "$work/root/etc"
        out=$(systemd-sysusers --dry-run --root="$work/root" "$sysusers" 2>&1)
        rc=$?
        echo "$out"
        [ $rc -eq 0 ] || fail "systemd-sysusers --dry-run (exit $rc)"
        echo "$out" | grep -q "r2dlidard" || fail "systemd-sysusers would not create r2dlidard"
    fi
elif [ "$mode" = security ]; then
    generator=$5 source=$6
    if ! command -v systemd-analyze >/dev/null 2>&1; then
        echo "systemd-analyze not installed: skipping the exposure check"
        exit 77
    fi
    bound=12  # --threshold= is in tenths: exposure 1.2
    printf '#!/bin/sh\nexit 0\n' >"$work/r2dlidard"
    chmod +x "$work/r2dlidard"
    printf '127.0.0.1 localhost\n::1 localhost\n192.0.2.10 lidar.lan\n' >"$work/hosts"
    cat >"$work/remote.toml" <<'TOML'
[lidar]
device = "tcp://lidar.lan:10940"
[ptu]
device = "tcp://[2001:db8::7]:4000"
[control]
tcp = "0.0.0.0:9000"
allow_remote = true
TOML
    printf '[lidar]\ndevice = "tcp://192.0.2.10:10940"\n' >"$work/mixed.toml"
    printf '[lidar]\ndevice = "tcp://lidar.example:10940"\n' >"$work/unknown-host.toml"
    printf '[lidar]\ndevice = "udp://nowhere"\n' >"$work/bad.toml"

    # check_case NAME CONFIG FAMILIES ALLOW: the drop-in's two lists, the score, verify.
    check_case() {
        local name=$1 cfg=$2 families=$3 allow=$4 d="$work/$1"
        mkdir -p "$d"
        sed "s|^ExecStart=$bindir/r2dlidard |ExecStart=$work/r2dlidard |" "$service" >"$d/r2dlidard.service"
        cp "$socket" "$d/r2dlidard.socket"
        if ! "$generator" --config "$cfg" --hosts "$work/hosts" "$d" "$d/early" "$d/late" 2>"$d/generator.err"; then
            cat "$d/generator.err"
            fail "$name: r2dlidard-generator failed"
            return
        fi
        local dropin="$d/r2dlidard.service.d/50-network.conf"
        has "$dropin" "RestrictAddressFamilies=$families"
        has "$dropin" "IPAddressDeny=any"
        has "$dropin" "IPAddressAllow="  # the reset, then the list if any
        if [ -z "$allow" ]; then lacks "$dropin" '^IPAddressAllow=.'; else has "$dropin" "IPAddressAllow=$allow"; fi
        local out rc
        out=$(systemd-analyze security --offline=yes --threshold=$bound "$d/r2dlidard.service" 2>&1)
        rc=$?
        echo "$name: $(echo "$out" | grep -F 'Overall exposure level')"
        [ $rc -eq 0 ] || { echo "$out" | grep -F '✗'; fail "$name: exposure above 1.2 (exit $rc)"; }
        out=$(cd "$d" && systemd-analyze verify --man=no --generators=no ./r2dlidard.service ./r2dlidard.socket 2>&1)
        rc=$?
        [ $rc -eq 0 ] && [ -z "$out" ] || { echo "$out"; fail "$name: systemd-analyze verify (exit $rc)"; }
    }
    check_case robot "$source/config/r2dlidard.toml" "AF_UNIX AF_NETLINK" ""
    check_case sim "$source/config/sim/r2dlidard-sim.toml" "AF_UNIX AF_INET" "localhost"
    check_case mixed "$work/mixed.toml" "AF_UNIX AF_INET AF_NETLINK" "localhost 192.0.2.10"
    check_case remote "$work/remote.toml" "AF_UNIX AF_INET AF_INET6" "any"
    check_case unknown-host "$work/unknown-host.toml" "AF_UNIX AF_NETLINK" ""
    grep -qF "'lidar.example' is not in /etc/hosts" "$work/unknown-host/generator.err" ||
        fail "unknown-host: no reason on stderr"
    check_case bad "$work/bad.toml" "AF_UNIX AF_NETLINK" ""
    grep -qF "bad.toml:2:10: key 'lidar.device'" "$work/bad/generator.err" || fail "bad: no reason on stderr"

    # The bound bites: the same unit with the network opened again and without the user
    # namespace (the settings this check guards) must score above it.
    mkdir -p "$work/loose"
    cp -r "$work/mixed/." "$work/loose/"
    printf '[Service]\nRestrictAddressFamilies=\nIPAddressDeny=\nPrivateUsers=no\nProtectProc=default\nProcSubset=all\n' \
        >"$work/loose/r2dlidard.service.d/90-loose.conf"
    if systemd-analyze security --offline=yes --threshold=$bound "$work/loose/r2dlidard.service" >/dev/null 2>&1; then
        fail "a loosened unit passes the threshold: the check cannot fail"
    fi
else
    echo "usage: $0 install|verify|security <build dir> <work dir> <bindir> [<generator> <source dir>]"
    exit 2
fi

[ $failures -eq 0 ] && echo "ok: $mode" || exit 1
