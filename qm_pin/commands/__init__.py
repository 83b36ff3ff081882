"""Sub-commands of ``qm-pin`` (one module each, see :mod:`qm_pin.cli`), and
:mod:`qm_pin.commands.options`, the options they share (one meaning per name)."""
