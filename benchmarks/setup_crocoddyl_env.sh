#!/usr/bin/env bash
# Creates the Crocoddyl benchmark environment (never a runtime dependency of qm-pin).
# crocoddyl 3.2.1 with pin 4.1.0 silently drops gravity and crashes in calcDiff; with
# pin 4.0.0 it works, so both are pinned here.  Usage:
#   bash benchmarks/setup_crocoddyl_env.sh [VENV_DIR]     (default /tmp/qm-pin-croc)
set -euo pipefail
VENV="${1:-${QM_PIN_CROC_VENV:-/tmp/qm-pin-croc}}"
PY="${PYTHON:-python3.11}"
if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
fi
"$VENV/bin/pip" install -q "crocoddyl==3.2.1" "pin==4.0.0" numpy
"$VENV/bin/python" -c "import crocoddyl, pinocchio; print('crocoddyl', crocoddyl.__version__, 'pinocchio', pinocchio.__version__)"
echo "Crocoddyl environment ready: $VENV"
