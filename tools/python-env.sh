#!/usr/bin/env sh
# Makes the Python environment the tests and benchmarks use: a virtual environment under
# target/py with the OpenCV peer's packages (tools/opencv), and schemathesis and
# openapi-spec-validator for the API's tests against its own OpenAPI document, cyclonedds (Eclipse
# Cyclone DDS: the ROS 2 end-to-end test's independent DDS peer, tools/ros2) (docs/development.md
# says what else to add to regenerate fixtures). A stock Debian or Ubuntu Python refuses `pip install` outside a
# virtual environment (PEP 668), so nothing is installed system-wide. Safe to run again: it only
# installs what is missing. The benchmarks find target/py by themselves (ASTERISM_PYTHON overrides).
set -eu
cd "$(dirname "$0")/.."
venv=target/py
packages="opencv-python-headless numpy schemathesis openapi-spec-validator prometheus_client jsonschema rfc3339-validator cyclonedds"
if [ ! -x "$venv/bin/python3" ]; then
  mkdir -p target
  if ! python3 -m venv "$venv" 2>/dev/null; then
    rm -rf "$venv"
    echo "python-env: 'python3 -m venv' failed; on Debian or Ubuntu install it with: sudo apt-get install python3-venv" >&2
    exit 1
  fi
fi
if ! "$venv/bin/python3" -c "import cv2, numpy, schemathesis, openapi_spec_validator, prometheus_client, jsonschema, rfc3339_validator, cyclonedds.idl" 2>/dev/null; then
  "$venv/bin/python3" -m pip install --quiet --disable-pip-version-check $packages
fi
