#!/usr/bin/env bash
# The whole test suite: lint and types, then pytest over tests/ (unit tests of every core and graph tests
# that start real node processes).  Run through `make test`, which does the set-up first.
set -uo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
# shellcheck source=scripts/env.sh
source scripts/env.sh
echo "[test] ruff (ament_flake8 settings)"
ruff check . || exit 1
echo "[test] mypy (latent_policy_common and the node modules; pyproject.toml [tool.mypy])"
python -m mypy || exit 1
# The whole suite (no arguments: make test, .ci/run) runs on LP_TEST_WORKERS pytest-xdist
# workers (default 2), the tests that share the session's reference campaign in one xdist group
# on one worker (tests/conftest.py); with arguments (e.g. -k ...) one process unless
# LP_TEST_WORKERS is set; LP_TEST_WORKERS=0: one process.  Why and the measured times:
# docs/testing.md.
if [ "$#" -eq 0 ]; then workers="${LP_TEST_WORKERS:-2}"; else workers="${LP_TEST_WORKERS:-0}"; fi
xdist=()
if [ "$workers" != 0 ]; then xdist=(-n "$workers" --dist loadgroup); fi
echo "[test] pytest${xdist[*]:+ ${xdist[*]}}"
python -m pytest tests "${xdist[@]}" "$@"
rc=$?
# Exit 5 means no test was collected: that is a failure of the suite, not a pass.
if [ "$rc" -eq 5 ]; then echo "[test] pytest collected no tests" >&2; exit 1; fi
"$VIRTUAL_ENV/bin/fastdds" shm clean >/dev/null 2>&1 || true
exit "$rc"
