#!/usr/bin/env bash
# Issue 31's targets, each with lensqc's figure and its peer's, in one Markdown table (and, with
# --write-docs, in README.md and docs/performance.md between the bench:targets markers).
#
#   bash bench/qc/targets.sh [--runs N] [--with-10m] [--no-1m] [--write-docs] [--lensqc PATH]
#
# Runs bench/qc/targets.py with the system python, which imports Debian's python3-open3d (the
# peer); without it the peer's rows say "peer not available". See bench/qc/README.md.
set -euo pipefail
cd "$(dirname "$0")/../.."
exec /usr/bin/python3 bench/qc/targets.py "$@"
