#!/usr/bin/env bash
# The whole test suite: Rust unit + integration tests, then the Python tests that check
# liayn against independent implementations (Gymnasium, Cyclone DDS, mcap, rosbags).
# Run launch_scripts/setup.sh once before (it is idempotent; .ci/run does both).
#
#   launch_scripts/test.sh           # everything (what CI runs)
#   launch_scripts/test.sh --quick   # before a commit: every crate's unit tests, the doc
#                                    # tests and one short composed graph over DDS
set -euo pipefail
cd "$(dirname "$0")/.."
quick=false
case ${1:-} in
    --quick) quick=true ;;
    "") ;;
    *) echo "usage: $0 [--quick]" >&2; exit 2 ;;
esac
# The Python tests and the graph tests drive the release binaries.
cargo build --release --workspace --bins
if $quick; then
    cargo test --release --workspace --lib --bins
    cargo test --release --workspace --doc
    cargo test --release -p liayn --test graph the_composed_graph_runs_to_its_budget_and_every_node_ends_well
    exit
fi
cargo test --release --workspace
# Most Python tests wait on processes and DDS discovery rather than compute: two pytest
# workers (LIAYN_TEST_JOBS to change; 1 runs them in this process), each test on a DDS
# domain of its own (tests/python/conftest.py).
jobs=${LIAYN_TEST_JOBS:-2}
if [[ $jobs -gt 1 ]]; then
    .venv/bin/python -m pytest tests/python -q -n "$jobs" --durations=10
else
    .venv/bin/python -m pytest tests/python -q --durations=10
fi
