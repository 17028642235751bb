"""Sub-commands of the `pnd-fly` CLI: argument parsing only, then a call into the library."""
