#!/usr/bin/env bash
# The whole test suite: Rust unit + integration tests, then the Python tests that check
# liayn against independent implementations (Gymnasium, Cyclone DDS, mcap, rosbags).
# Run launch_scripts/setup.sh once before (it is idempotent; .ci/run does both).
set -euo pipefail
cd "$(dirname "$0")/.."
# The Python tests drive the release binaries.
cargo build --release --workspace --bins
cargo test --release --workspace
.venv/bin/python -m pytest tests/python -q
