#!/usr/bin/env bash
# Starts a one-node Slurm test cluster (munged, slurmctld, slurmd) on this machine for
# econ's Slurm executor test (tests/slurm.rs). Needs root (apt-get, daemons). Idempotent:
# daemons already running are left alone. Stop with tools/slurm/stop_test_cluster.sh.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
state="${ECON_SLURM_STATE:-/var/lib/econ-test-slurm}"

if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q
    apt-get install -y -q --no-install-recommends slurm-wlm munge
fi

host="$(hostname -s)"
cpus="$(nproc)"
mkdir -p "$state/ctld" "$state/d" /etc/slurm /etc/munge /var/log/munge /var/lib/munge /run/munge
sed -e "s|@HOST@|$host|g" -e "s|@CPUS@|$cpus|g" -e "s|@STATE@|$state|g" "$here/slurm.conf.template" > /etc/slurm/slurm.conf
# cgroup.conf is read by some plugins even when unused; an empty one silences the warning.
[ -f /etc/slurm/cgroup.conf ] || echo "CgroupPlugin=autodetect" > /etc/slurm/cgroup.conf

if [ ! -s /etc/munge/munge.key ]; then
    dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
fi
if id munge >/dev/null 2>&1; then
    chown munge:munge /etc/munge/munge.key /etc/munge /var/log/munge /var/lib/munge /run/munge
    chmod 0400 /etc/munge/munge.key
    chmod 0700 /etc/munge /var/log/munge /var/lib/munge
    chmod 0755 /run/munge
fi
if ! munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; then
    if id munge >/dev/null 2>&1; then
        su -s /bin/sh munge -c "munged --force" || munged --force
    else
        munged --force
    fi
    for _ in $(seq 50); do munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1 && break; sleep 0.2; done
fi

pidalive() { [ -f "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }
pidalive "$state/slurmctld.pid" || slurmctld -c
pidalive "$state/slurmd.pid" || slurmd

for _ in $(seq 120); do
    if sinfo -h -o '%t' 2>/dev/null | grep -qx 'idle'; then
        echo "slurm test cluster up: node $host, $cpus CPUs, partition debug"
        sinfo
        exit 0
    fi
    sleep 0.5
done
echo "error: the Slurm node did not become idle within 60 s; logs: $state/slurmctld.log $state/slurmd.log" >&2
sinfo >&2 || true
tail -n 20 "$state/slurmctld.log" "$state/slurmd.log" >&2 || true
exit 1
