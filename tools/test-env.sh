#!/usr/bin/env sh
# Sets up everything the tests need beyond the Rust toolchain, on a fresh Debian or Ubuntu machine:
# - Debian packages, installed with apt-get when missing (as root, or through sudo):
#   chromium and chromium-driver (the live map page's browser test), mosquitto (VDA 5050 over MQTT),
#   systemd (systemd-analyze verifies deploy/), python3-venv, postgresql (the PostgreSQL store and the
#   two-server failover tests start clusters of their own through tools/postgres.sh);
# - the Python environment under target/py (tools/python-env.sh: OpenCV peer, schemathesis,
#   openapi-spec-validator, prometheus_client, jsonschema, cyclonedds).
# The tests start and stop their own services on free ports; nothing is left running.
# Safe to run again: it only installs what is missing.
set -eu
cd "$(dirname "$0")/.."
missing=""
python3 -c "import venv, ensurepip" 2>/dev/null || missing="$missing python3-venv"
command -v chromium >/dev/null 2>&1 || missing="$missing chromium"
command -v chromedriver >/dev/null 2>&1 || missing="$missing chromium-driver"
{ [ -x /usr/sbin/mosquitto ] || command -v mosquitto >/dev/null 2>&1; } || missing="$missing mosquitto"
command -v systemd-analyze >/dev/null 2>&1 || missing="$missing systemd"
ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || missing="$missing postgresql"
if [ -n "$missing" ]; then
  if [ "$(id -u)" -eq 0 ]; then
    sudo=""
  elif command -v sudo >/dev/null 2>&1; then
    sudo="sudo"
  else
    echo "test-env: these Debian packages are missing and I am not root:$missing" >&2
    exit 1
  fi
  echo "test-env: apt-get install$missing"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq $missing
fi
exec tools/python-env.sh
