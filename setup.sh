#!/usr/bin/env bash
# Set everything up on a fresh Debian machine (Python >= 3.11), then run one thing:
#   ./setup.sh demo [ARGS]   the simulated pipeline rotating an object (beltgrip demo ARGS)
#   ./setup.sh test [ARGS]   the test suite (pytest ARGS)
#   ./setup.sh lint          ruff check and format check
#   ./setup.sh env           only set up; then use .venv/bin/beltgrip
#   ./setup.sh lock          rewrite constraints.txt with the newest versions pyproject.toml
#                            allows (then test them: docs/dependencies.md)
# It installs the tested set, constraints.txt, so a fresh machine gets the versions the
# tests passed with. Idempotent: a second run reuses .venv and reinstalls only when
# pyproject.toml or constraints.txt changed.
set -euo pipefail
cd "$(dirname "$0")"
verb=${1:-env}; shift || true

need_apt=()
# pyrealsense2 loads the system's libusb-1.0 at import time (capture node only).
ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || need_apt+=(libusb-1.0-0)
# The security tests and beltgrip.security.certs make certificates with the openssl CLI.
command -v openssl >/dev/null || need_apt+=(openssl)
PY=${PYTHON:-python3}
"$PY" -c 'import sys; assert sys.version_info >= (3, 11)' 2>/dev/null || {
  echo "setup.sh: needs Python >= 3.11 as '$PY' (set PYTHON=...)" >&2; exit 1; }
"$PY" -c 'import venv, ensurepip' 2>/dev/null || need_apt+=(python3-venv)
if ((${#need_apt[@]})); then
  if [[ $(id -u) == 0 ]]; then SUDO=""; elif command -v sudo >/dev/null; then SUDO=sudo; else
    echo "setup.sh: please install ${need_apt[*]} (apt-get) and rerun" >&2; exit 1; fi
  echo "setup.sh: installing system packages: ${need_apt[*]}"
  $SUDO apt-get install -y -q "${need_apt[@]}" >/dev/null 2>&1 || {
    $SUDO apt-get update -q >/dev/null && $SUDO apt-get install -y -q "${need_apt[@]}" >/dev/null; }
fi

if [[ ! -x .venv/bin/python ]]; then
  echo "setup.sh: creating .venv"
  "$PY" -m venv .venv
fi
if [[ $verb == lock ]]; then
  # The newest versions the lower bounds in pyproject.toml allow, resolved in a scratch
  # venv so that .venv keeps the tested set until the new one is installed and tested.
  echo "setup.sh: resolving the newest allowed versions in .venv-lock"
  rm -rf .venv-lock
  "$PY" -m venv .venv-lock
  .venv-lock/bin/python -m pip install -q --upgrade pip
  .venv-lock/bin/python -m pip install -q -e '.[test,cluster,live]'
  {
    sed -n '/^#/p' constraints.txt
    .venv-lock/bin/python -m pip freeze --all --exclude-editable | grep -i '^pip=='
    .venv-lock/bin/python -m pip freeze --exclude-editable
  } >constraints.txt.new
  mv constraints.txt.new constraints.txt
  rm -rf .venv-lock
  git --no-pager diff --stat -- constraints.txt 2>/dev/null || true
  echo "setup.sh: constraints.txt rewritten; now ./setup.sh test, look at a demo frame, commit"
  exit 0
fi

stamp=.venv/.beltgrip-installed
if [[ ! -f $stamp || pyproject.toml -nt $stamp || constraints.txt -nt $stamp ]]; then
  echo "setup.sh: installing beltgrip and the tested dependency set (constraints.txt) into .venv (a few minutes the first time)"
  .venv/bin/python -m pip install -q -c constraints.txt pip
  .venv/bin/python -m pip install -q -c constraints.txt -e '.[test,cluster,live]'
  touch "$stamp"
fi

case "$verb" in
  demo) exec .venv/bin/beltgrip demo "$@" ;;
  test) exec .venv/bin/python -m pytest "$@" ;;
  lint) .venv/bin/ruff check . && exec .venv/bin/ruff format --check . ;;
  env) echo "setup.sh: ready; run .venv/bin/beltgrip --help" ;;
  *) echo "setup.sh: unknown verb '$verb' (demo, test, lint, env, lock)" >&2; exit 2 ;;
esac
