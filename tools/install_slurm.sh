#!/usr/bin/env bash
# The farm tier's Slurm (idempotent; quick when present): Debian's slurmctld, slurmd, slurm-client and munge.
# tests/farm starts its own one-node cluster on localhost from them (tests/farm/slurm_cluster.py) and stops it;
# the tests never use the packages' own services or configuration.
set -euo pipefail
need=()
for pkg in slurmctld slurmd slurm-client munge; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
    SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi
echo "slurm: slurm-client $(dpkg-query -W -f='${Version}' slurm-client), $(munged --version 2>&1 | head -1)"
