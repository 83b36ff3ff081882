"""Infrastructure of qm-pin, below every other layer: atomic outputs, the on-disk cache,
the C compiler of generated code, input checks, errors, clean stops on signals, lazy
package names, run status and terminal output.  It imports no other qm_pin package."""
