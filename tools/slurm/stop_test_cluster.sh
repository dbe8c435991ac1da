#!/usr/bin/env bash
# Stops the daemons tools/slurm/start_test_cluster.sh started (slurmd, slurmctld, munged),
# by the pid files they wrote. Leaves the packages installed.
set -uo pipefail
state="${ECON_SLURM_STATE:-/var/lib/econ-test-slurm}"
stop() {
    local pidfile="$1"
    [ -f "$pidfile" ] || return 0
    local pid
    pid="$(cat "$pidfile")"
    if kill -0 "$pid" 2>/dev/null; then
        kill "$pid"
        for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.2; done
    fi
    rm -f "$pidfile"
}
stop "$state/slurmd.pid"
stop "$state/slurmctld.pid"
for f in /run/munge/munged.pid /var/run/munge/munged.pid; do stop "$f"; done
echo "slurm test cluster stopped"
