"""Sub-commands of ``qm-pin`` (one module each, see :mod:`qm_pin.cli`)."""
