"""Sub-commands of the ``apfsa-mj`` command line, one module each."""
