#!/usr/bin/env bash
# Ground-station conformance tests (pymavlink). Needs: pip install pymavlink pytest
set -euo pipefail
cd "$(dirname "$0")/../.."
python3 -m pytest -q tests/gcs/test_tlog.py "$@"
